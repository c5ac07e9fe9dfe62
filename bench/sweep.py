"""Four trials at once on the sweep engine against the same four run one after the other, each
alone with every core, on one machine, side by side in one run.

    python bench/sweep.py [--env HalfCheetah-v5] [--steps 2000] [--out bench/out/sweep]

Both phases are one ``grd-viz sweep`` of the same 4 trials (GRD, seeds 0-3): ``alone`` with
``--cpus-per-trial <cores>`` (Ray runs one trial at a time, each with every core's thread), ``at
once`` with ``--cpus-per-trial <cores / 4>`` (all four together, one thread each). A first short
trial fills torch.compile's cache, so neither phase pays for compiling. It prints, per phase, the
wall time, the sweep's throughput (all trials' env steps / wall seconds) and the sum of the
trials' own training steps/s (from their metrics.jsonl), and the ratios at once / alone; it
writes them to ``OUT/sweep.txt``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parent.parent


def sweep(out: Path, env: str, steps: int, seeds: list[int], cpus: float) -> float:
    cmd = [sys.executable, "-m", "grd_viz.cli", "sweep", "--envs", env, "--methods", "grd", "--seeds",
           *map(str, seeds), "--out", str(out), "--cpus-per-trial", str(cpus), "--no-progress",
           "--set", f"steps={steps}", "--set", "warmup_steps=500", "--set", f"eval_every={steps}",
           "--set", f"checkpoint_every={steps}", "--set", "eval_episodes=1", "--set", "log_every=250"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"sweep failed:\n{r.stdout}\n{r.stderr}")
    return time.perf_counter() - t0


def trial_sps(folder: Path) -> float:
    """A trial's mean training steps/s after warm-up (its metrics' train records with updates)."""
    rec = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines() if line.strip()]
    sps = [r["sps"] for r in rec if r.get("kind") == "train" and r.get("sps") and r.get("updates", 0) > 0]
    return sum(sps) / len(sps) if sps else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="HalfCheetah-v5")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "sweep")
    a = ap.parse_args()
    cores = os.cpu_count() or 1
    work = a.out / "runs"
    shutil.rmtree(work, ignore_errors=True)
    seeds = [0, 1, 2, 3]
    sweep(work / "warm", a.env, 600, [9], cores)  # fills the compile cache
    alone = sweep(work / "alone", a.env, a.steps, seeds, cores)
    together = sweep(work / "together", a.env, a.steps, seeds, cores / 4)
    total = len(seeds) * a.steps
    sps_alone = sum(trial_sps(work / "alone" / f"{a.env}-grd-s{s}") for s in seeds)
    sps_together = sum(trial_sps(work / "together" / f"{a.env}-grd-s{s}") for s in seeds)
    lines = [f"{a.env}, GRD, 4 trials x {a.steps} steps, {cores} cores (grd-viz sweep on a local Ray)",
             f"{'':34} {'wall s':>8} {'sweep steps/s':>14} {'sum of trials steps/s':>22}",
             f"{'one after the other, each alone':34} {alone:8.1f} {total / alone:14.1f} {sps_alone:22.1f}",
             f"{'4 at once (cpus-per-trial ' + format(cores / 4, 'g') + ')':34} {together:8.1f} "
             f"{total / together:14.1f} {sps_together:22.1f}",
             f"ratio at once / alone: sweep throughput {alone / together:.2f}x, sum of trials' steps/s "
             f"{sps_together / sps_alone:.2f}x"]
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "sweep.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
