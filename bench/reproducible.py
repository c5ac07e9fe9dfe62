"""What numbers that do not depend on the thread count cost: the GRD update with them and without.

    python bench/reproducible.py [--env HalfCheetah-v5] [--rounds 3] [--updates 40]

grd-viz makes a run's numbers the same at any thread count (docs/design.md, "Faults"): MKL's strict
conditional numerical reproducibility (``MKL_CBWR=AUTO,STRICT``, read when MKL starts) and the
compiled updates' reductions kept off parallel splits (``grd_viz.fast.compiling``). Both can only
be chosen when a process starts, so each measurement is a child process: ``strict`` (what
grd-viz does) and ``free`` (``MKL_CBWR=AUTO``, reductions split as inductor likes), alternating
round by round. Each child fills a buffer, compiles, and times ``--updates`` full GRD updates at
the machine's thread count; the median update time per round, and per round the ratio of the
pair. Writes ``bench/out/reproducible.txt``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CHILD = """
import json, sys, time
sys.path.insert(0, {bench!r})
free = sys.argv[1] == "free"
if free:
    from grd_viz.fast import compiling
    compiling._serial_reductions = lambda: False
import numpy as np
import torch
import throughput as T
env_id, n = sys.argv[2], int(sys.argv[3])
cfg, env, agent, buf, obs, rng = T.setup(env_id, "grd", 3000, 5)
for _ in range(5):
    agent.update(buf, rng)
times = []
for _ in range(n):
    t = time.perf_counter()
    agent.update(buf, rng)
    times.append(time.perf_counter() - t)
print(json.dumps({{"median_s": float(np.median(times)), "threads": torch.get_num_threads()}}))
"""


def child(mode: str, env_id: str, updates: int) -> dict:
    env = dict(os.environ)
    env["MKL_CBWR"] = "AUTO,STRICT" if mode == "strict" else "AUTO"
    r = subprocess.run([sys.executable, "-c", CHILD.format(bench=str(ROOT / "bench")), mode, env_id, str(updates)],
                       capture_output=True, text=True, env=env, cwd=ROOT)
    if r.returncode != 0:
        raise SystemExit(f"{mode}: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="HalfCheetah-v5")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--updates", type=int, default=40)
    a = ap.parse_args()
    strict, free = [], []
    for k in range(a.rounds):
        s, f = child("strict", a.env, a.updates), child("free", a.env, a.updates)
        strict.append(s["median_s"]), free.append(f["median_s"])
        print(f"round {k + 1}: strict {s['median_s'] * 1e3:.2f} ms, free {f['median_s'] * 1e3:.2f} ms "
              f"({s['threads']} threads)", flush=True)
    ratios = [x / y for x, y in zip(strict, free)]
    lines = [f"{a.env}, the full GRD update, median of {a.updates} per child process, {a.rounds} alternating rounds",
             f"strict (MKL_CBWR=AUTO,STRICT, serial reductions): {np.median(strict) * 1e3:.2f} ms",
             f"free (MKL_CBWR=AUTO, reductions split):          {np.median(free) * 1e3:.2f} ms",
             f"strict / free: {np.median(ratios):.3f}x (rounds {min(ratios):.3f}-{max(ratios):.3f})"]
    out = ROOT / "bench" / "out" / "reproducible.txt"
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
