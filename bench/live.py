"""Cost of live Rerun logging on training throughput, side by side in one run.

    python bench/live.py [--env HalfCheetah-v5] [--steps 3000] [--warmup 1000]

Trains the same config (same seed) twice, alternating, sink off and sink on (``--rerun-save`` to a
temporary .rrd), with frequent logging (every 100 steps) and evaluation (every 1000) so the sink
has work; prints the steps/s after warm-up of each and their ratio. Target: the sink costs at
most 5% (ratio >= 0.95).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from grd_viz.config import TrainConfig  # noqa: E402
from grd_viz.learn.trainer import train  # noqa: E402
from grd_viz.view.live import LiveLogger  # noqa: E402
from grd_viz.view.sinks import Sink  # noqa: E402


def run(cfg: TrainConfig, rrd: Path | None) -> tuple[float, float]:
    """(steps/s over the post-warm-up steps, seconds spent in logging teardown)."""
    logger = LiveLogger(Sink("save", path=str(rrd)), echo=lambda m: None) if rrd else None
    marks: dict[str, float] = {}

    def on_event(kind, record):
        if logger is not None:
            logger(kind, record)
        if kind == "train" and record["step"] == cfg.warmup_steps:
            marks["start"] = time.perf_counter()
        if kind == "end":
            marks["end"] = time.perf_counter()

    train(cfg, on_event=on_event, overwrite=True)  # every round in the same folder
    t_end = time.perf_counter()
    return (cfg.steps - cfg.warmup_steps) / (marks["end"] - marks["start"]), t_end - marks["end"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="HalfCheetah-v5")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--warmup", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=0)
    a = ap.parse_args()
    off, on = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(a.rounds):
            for with_sink in ((False, True) if r % 2 == 0 else (True, False)):
                cfg = TrainConfig(env=a.env, steps=a.steps, warmup_steps=a.warmup, log_every=100, eval_every=1000,
                                  eval_episodes=1, checkpoint_every=a.steps, out=f"{tmp}/run", progress=False,
                                  threads=a.threads, save_buffer=False)
                rrd = Path(tmp) / f"live{r}.rrd" if with_sink else None
                sps, teardown = run(cfg, rrd)
                (on if with_sink else off).append(sps)
                size = f"  .rrd {rrd.stat().st_size / 1e6:.2f} MB" if rrd else ""
                print(f"round {r}  sink {'on ' if with_sink else 'off'}  {sps:7.2f} steps/s  "
                      f"teardown {teardown:.2f} s{size}",
                      flush=True)
    m_off, m_on = sum(off) / len(off), sum(on) / len(on)
    print(json.dumps({"env": a.env, "steps": a.steps, "sps_off": round(m_off, 2), "sps_on": round(m_on, 2),
                      "ratio_on_over_off": round(m_on / m_off, 4)}))
    print(f"sink on / sink off = {m_on / m_off:.3f}  (target >= 0.95)")


if __name__ == "__main__":
    main()
