"""Runs that share the machine: N ``grd-viz train`` runs at once against one run alone.

    python bench/sharing.py [--env HalfCheetah-v5] [--runs 2] [--steps 2000] [--modes default all-cores PASSIVE]

Modes: ``default`` is ``grd-viz train`` as a user runs it (``--threads 0``: the runs share the
cores, see grd_viz.learn.cores); ``all-cores`` gives every run ``--threads <cores>`` (what each would
take without sharing); ``PASSIVE`` is all-cores with ``OMP_WAIT_POLICY=PASSIVE`` set by hand.
For each mode it runs one run alone, then ``--runs`` runs side by side, and reads each run's
steps/s from its metrics.jsonl after warm-up and the compile. It prints the lone run's steps/s,
each concurrent run's, their sum, the ratio sum / lone (the target is >= 0.85x), and each
mode's lone run against the default's (a lone run must lose nothing).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def command(a, out: Path, seed: int, mode: str) -> list[str]:
    threads = ["--threads", str(os.cpu_count())] if mode != "default" else []
    return [sys.executable, "-m", "grd_viz.cli", "train", *threads, "--env", a.env, "--steps", str(a.steps),
            "--warmup-steps", str(a.warmup), "--log-every", str(a.log_every), "--eval-every", str(a.steps),
            "--eval-episodes", "1", "--checkpoint-every", str(a.steps), "--no-save-buffer", "--no-progress",
            "--seed", str(seed), "--out", str(out)]


def steady_sps(run: Path, skip_until: int) -> float:
    """Steps/s over the logging intervals after ``skip_until`` (past warm-up and the compile)."""
    recs = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines() if l.strip()]
    sps = [r["sps"] for r in recs if r.get("kind") == "train" and r["step"] > skip_until and r.get("sps")]
    return statistics.median(sps) if sps else float("nan")


def launch(a, n: int, mode: str, tmp: Path) -> list[float]:
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if mode == "PASSIVE":
        env["OMP_WAIT_POLICY"] = "PASSIVE"
    runs = [tmp / f"{mode}-{n}-{i}-{time.monotonic_ns()}" for i in range(n)]
    procs = [subprocess.Popen(command(a, d, i, mode), env=env, cwd=ROOT, stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE,
                              text=True) for i, d in enumerate(runs)]
    for p in procs:
        _, err = p.communicate()
        if p.returncode != 0:
            sys.exit(f"bench/sharing.py: a run failed: {err.strip().splitlines()[-1] if err.strip() else p.returncode}")
    # skip warm-up and the first two intervals of updates (the compile)
    return [steady_sps(d, a.warmup + 2 * a.log_every) for d in runs]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="HalfCheetah-v5")
    ap.add_argument("--runs", type=int, default=2)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--warmup", type=int, default=1000)
    ap.add_argument("--log-every", type=int, default=250)
    ap.add_argument("--modes", nargs="+", default=["default", "all-cores", "PASSIVE"],
                    choices=["default", "all-cores", "PASSIVE"])
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "sharing.txt"))
    a = ap.parse_args()
    lines = [f"{a.runs} runs of grd-viz train --env {a.env} side by side vs one alone; {os.cpu_count()} cores; "
             f"steps/s after warm-up and compile (median of {a.log_every}-step intervals)"]
    lone_default = None
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        for mode in a.modes:
            lone = launch(a, 1, mode, tmp)[0]
            together = launch(a, a.runs, mode, tmp)
            lone_default = lone if mode == "default" else lone_default
            vs = (f"; lone vs the default's lone {lone / lone_default:.2f}x" if lone_default and mode != "default"
                  else "")
            line = (f"{mode:>9}: alone {lone:6.1f} steps/s; together "
                    f"{' + '.join(f'{x:.1f}' for x in together)} = {sum(together):6.1f}: "
                    f"{sum(together) / lone:.2f}x a lone run (target >= 0.85x){vs}")
            print(line, flush=True)
            lines.append(line)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text("\n".join(lines) + "\n")
    print(f"{a.out}: written")


if __name__ == "__main__":
    main()
