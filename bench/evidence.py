"""Does the evidence of a reward edge mean what it says? Held-out draws, placebos, intervals.

    python bench/evidence.py train [--runs DIR] [--jobs 1] [--only 12k|50k]   # the GRD runs (long)
    python bench/evidence.py score [--runs DIR]                                # evidence on their buffers

``DRAWS`` are RandomMDP structures drawn once from a fixed seed (``draws()``), before any run was
made on them: 6-12 state dims, 2-4 actions, episodes of 50-400 steps, rewards x0.1 to x10, 2-4
reward parents with parents of their own, 1-2 echo distractors, and weak quadratic or linear
action terms. Nothing was chosen on them. Each draw is trained with the README's small-env flags
(``--warmup-steps 2000 --causal-lr 5e-3``) under both forms of L_sp (``default``: relative
weights; ``authors``: their code's gated mean) for 2 seeds, to 12k steps (the folder is kept as
``<run>@12k``) and then resumed to 50k. Runs live under ``--runs`` (default ``runs/evidence``:
buffers are large and not committed); a finished run is not run again.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fidelity import SYNTHETIC, form_args  # noqa: E402

from grd_viz.errors import GrdVizError  # noqa: E402
from grd_viz.learn.runstate import load_checkpoint  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "out" / "evidence"
ENV = "grd_viz/RandomMDP-v0"
FORMS = ("default", "authors")
SEEDS = (0, 1)
STEPS = (12_000, 50_000)
MASTER_SEED = 20261217  # the draws' one seed; fixed before any run


def draws(n: int = 10) -> dict[str, tuple[dict, int]]:
    """name -> (RandomMDP kwargs, episode length) of ``n`` structures from MASTER_SEED."""
    g = np.random.default_rng(MASTER_SEED)
    out = {}
    for k in range(n):
        kw = {"structure_seed": 1000 + k, "state_dims": int(g.integers(6, 13)), "action_dims": int(g.integers(2, 5)),
              "reward_parents": int(g.integers(2, 5)), "distractors": int(g.integers(1, 3)),
              "reward_scale": float(f"{10 ** g.uniform(-1, 1):.3g}"), "action_terms": "mixed"}
        T = int(g.choice([50, 100, 200, 300, 400]))
        out[f"E{k:02d}-d{kw['state_dims']}a{kw['action_dims']}-T{T}-x{kw['reward_scale']:g}"] = (kw, T)
    return out


DRAWS = draws()


def run_dir(runs: Path, draw: str, form: str, seed: int, steps: int) -> Path:
    base = runs / f"{draw}-{form}-s{seed}"
    return base.with_name(base.name + "@12k") if steps == STEPS[0] else base


def _step_of(ck: Path) -> int:
    try:
        return load_checkpoint(ck).step if ck.exists() else 0
    except GrdVizError:
        return 0


def train_one(runs: Path, draw: str, form: str, seed: int, steps: int) -> str:
    """One run to ``steps``: the 12k run from scratch, the 50k run resumed from a copy of it."""
    out = run_dir(runs, draw, form, seed, steps)
    if _step_of(out / "checkpoint.pt") >= steps:
        return "done"
    kw, T = DRAWS[draw]
    if steps == STEPS[0] or not (out / "checkpoint.pt").exists():
        if steps != STEPS[0]:  # start the long run from the 12k one
            first = run_dir(runs, draw, form, seed, STEPS[0])
            if _step_of(first / "checkpoint.pt") < STEPS[0]:
                return "waits for its 12k run"
            shutil.rmtree(out, ignore_errors=True)
            shutil.copytree(first, out, ignore=shutil.ignore_patterns("run.lock"))
            cmd = ["--resume", str(out / "checkpoint.pt"), "--steps", str(steps)]
        else:
            cmd = ["--env", ENV, "--env-kwargs", json.dumps(kw), "--max-episode-steps", str(T), "--seed", str(seed),
                   "--steps", str(steps), "--eval-every", "2000", "--checkpoint-every", "2000", "--eval-episodes", "2",
                   "--out", str(out), *SYNTHETIC, *form_args(form, ENV), *(["--overwrite"] if out.exists() else [])]
    else:
        cmd = ["--resume", str(out / "checkpoint.pt"), "--steps", str(steps)]
    out.mkdir(parents=True, exist_ok=True)
    with open(out.parent / f"{out.name}.log", "a") as log:
        r = subprocess.run([sys.executable, "-m", "grd_viz.cli", "train", *cmd, "--threads", "1", "--no-progress"],
                           stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    return "ok" if r.returncode == 0 else f"failed ({r.returncode}; see {out.name}.log)"


def queue(only: str | None) -> list[tuple[str, str, int, int]]:
    """Every run, the cheap ones first: 12k default, 12k authors, then 50k by seed."""
    jobs = []
    if only in (None, "12k"):
        jobs += [(d, f, s, STEPS[0]) for f in FORMS for s in SEEDS for d in DRAWS]
    if only in (None, "50k"):
        jobs += [(d, f, s, STEPS[1]) for s in SEEDS for f in FORMS for d in DRAWS]
    return jobs


def train_all(a) -> None:
    runs = Path(a.runs)
    runs.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    with ThreadPoolExecutor(a.jobs) as pool:
        futures = [(job, pool.submit(train_one, runs, *job)) for job in queue(a.only)]
        for (d, f, s, n), fut in futures:
            print(f"{d}-{f}-s{s} to {n}: {fut.result()} ({time.time() - t0:.0f} s)", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["train", "score", "draws"])
    ap.add_argument("--runs", default="runs/evidence", help="where the run folders live (default runs/evidence)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--only", choices=["12k", "50k"], default=None)
    a = ap.parse_args()
    if a.what == "draws":
        for name, (kw, T) in DRAWS.items():
            print(name, T, json.dumps(kw))
    elif a.what == "train":
        train_all(a)


if __name__ == "__main__":
    main()
