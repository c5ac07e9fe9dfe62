"""How long the first compiled update takes on a cold machine: torch.compile's one-time cost.

    python bench/compile_time.py [--env HalfCheetah-v5]

In a child process per form with an empty inductor cache (``TORCHINDUCTOR_CACHE_DIR`` and the
triton/AOT caches in a fresh temporary folder, as on a machine that never compiled these
updates), then again in a child process on the cache it left (a second run on the same
machine): the wall time of the first update (tracing, lowering, the C++ compile), and of an
update after it as a check that the compiled form ran. Forms: SAC's update (``--method
sac-dense``) and GRD's full update (its step and the SAC update on the redistributed reward),
and a sampled action (``sac_grads.act``, ``--only-action`` alone, appended to the file),
each as one compiled program (the default), the same with a GEMM call for each small product
it writes as a loop (``gemm.LOOPS``), the same with SAC's program called from Python rather
than from C++ (``CompiledPart.cpp_wrapper``), and as its compiled parts
(``compiling.WHOLE = False``). Writes ``bench/out/compile_time.txt``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

OUT = Path(__file__).resolve().parent / "out" / "compile_time.txt"

CHILD = r"""
import json, os, sys, time
sys.path.insert(0, sys.argv[1])
os.environ.setdefault("MUJOCO_GL", "egl")
import torch
import throughput as T
from grd_viz.fast import compiling, gemm, sac_grads
env_id, method, form, threads = sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5])
torch.set_num_threads(threads)
compiling.WHOLE = form != "parts"
sac_grads.WHOLE_UPDATE.cpp_wrapper = form != "python"
gemm.LOOPS = form != "gemms"
cfg, env, agent, buf, obs, rng = T.setup(env_id, "sac-dense" if method == "act" else method, 2000, 0)
if method == "act":  # a sampled action, its own program (sac_grads.act)
    update = lambda: agent.act(obs)
elif method == "sac-dense":
    tb = buf.sample_transitions(cfg.batch_size, rng)
    update = lambda: agent.sac.update(tb.obs, tb.act, tb.dense, tb.next_obs, tb.done)
else:
    update = lambda: agent.update(buf, rng)
t = time.perf_counter(); update(); first = time.perf_counter() - t
for _ in range(3):
    update()
t = time.perf_counter()
for _ in range(10):
    update()
steady = (time.perf_counter() - t) / 10
print(json.dumps({"first": first, "steady": steady, "compiled": bool(agent.sac.compiled)}))
"""


FORMS = (("whole", "one program"),
         ("gemms", "one program, a GEMM call for each small product"),
         ("python", "one program, SAC's called from Python"),
         ("parts", "compiled parts"))
"""The forms: the default; the same with a GEMM call for each small product it writes as a loop
(``gemm.LOOPS``); the same with inductor's Python wrapper for SAC's program (where it is C++:
``CompiledPart.cpp_wrapper``); the compiled parts with the Adam steps between them."""


def child(env_id: str, method: str, form: str, threads: int, cache: Path) -> dict:
    env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": str(cache / "inductor"), "TRITON_CACHE_DIR": str(cache / "triton"),
           "TORCHINDUCTOR_FX_GRAPH_CACHE": "1", "TORCHINDUCTOR_AUTOGRAD_CACHE": "1"}
    bench = str(Path(__file__).resolve().parent)
    out = subprocess.run([sys.executable, "-c", CHILD, bench, env_id, method, form, str(threads)],
                         env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="HalfCheetah-v5")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--only-action", action="store_true", help="only the sampled action, appended to the file")
    a = ap.parse_args()
    import torch

    lines = [f"torch {torch.__version__}, {a.threads} threads, env {a.env}; the first update and a later one, "
             "in a child process with an empty compile cache (cold) and again on the cache it left (warm)"]
    methods = (("act", "SAC's sampled action"),) if a.only_action else (
        ("act", "SAC's sampled action"), ("sac-dense", "SAC update"), ("grd", "GRD full update"))
    for method, name in methods:
        for form, what in FORMS[:1] if method == "act" else FORMS:
            with tempfile.TemporaryDirectory() as d:
                cold = child(a.env, method, form, a.threads, Path(d))
                warm = child(a.env, method, form, a.threads, Path(d))
            lines.append(f"{name} [{what}]: cold first call {cold['first']:.1f} s, warm first call "
                         f"{warm['first']:.2f} s (a call after them: {cold['steady'] * 1e3:.2f} ms, one sample; "
                         "bench/throughput.py times the forms side by side)"
                         + ("" if cold["compiled"] else " (compile failed: eager)"))
            print(lines[-1], flush=True)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    if a.only_action:
        with OUT.open("a") as f:
            f.write("=== the sampled action alone (--only-action)\n" + "\n".join(lines) + "\n")
    else:
        OUT.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
