"""A run's scalars as TensorBoard event files: ``grd-viz train --tensorboard DIR``, so a GRD run
sits in TensorBoard beside the user's other runs. Written by the ``tensorboard`` package's own
writer (through ``torch.utils.tensorboard``), from the same records as metrics.jsonl: every
``train`` line's losses, speed and kept edges (``train/...``), each episode's delayed return
(``episode/return``), each evaluation's return, corr(r~, r) and MSE (``eval/...``), and, where the
evidence is taken, each reward edge's state (``evidence/<label>``: its code in
grd_viz.learn.evidence.STATES). The
step is the trainer's environment step, the wall time the record's own. Only this module imports
tensorboard (``pip install -e ".[tensorboard]"``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from grd_viz.errors import GrdVizError


def _writer(logdir: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise GrdVizError('--tensorboard needs the tensorboard package: pip install -e ".[tensorboard]" '
                          "(or pip install tensorboard)") from None
    return SummaryWriter(log_dir=str(logdir))


class TensorBoardLogger:
    """The trainer's ``on_event`` consumer that writes event files into ``logdir``."""

    SKIP = {"kind", "step", "time", "curve", "p_edge", "kept", "evidence", "updates", "episodes"}

    def __init__(self, logdir: str | Path):
        self.logdir = Path(logdir)
        try:
            self.logdir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise GrdVizError(f"--tensorboard {logdir}: cannot be created ({e.strerror})") from None
        self.w = _writer(self.logdir)

    def __call__(self, kind: str, record: dict[str, Any]) -> None:
        step, wall = record.get("step"), record.get("time")
        if kind == "train":
            for k, v in record.items():
                if k not in self.SKIP and isinstance(v, (int, float)) and not isinstance(v, bool):
                    self.w.add_scalar(f"train/{k}", v, step, walltime=wall)
        elif kind == "episode":
            self.w.add_scalar("episode/return", record["return"], step, walltime=wall)
            self.w.add_scalar("episode/length", record["length"], step, walltime=wall)
        elif kind == "eval":
            for k in ("eval_return", "eval_return_std", "reward_corr", "reward_mse"):
                v = record.get(k)
                if isinstance(v, (int, float)) and v == v:
                    self.w.add_scalar(f"eval/{k}", v, step, walltime=wall)
            ev = record.get("evidence")
            if isinstance(ev, dict):
                from grd_viz.learn.evidence import STATES

                labels = record.get("evidence_labels") or {}
                for group, states in ev["states"].items():
                    for i, s in enumerate(states):
                        name = labels.get(group, [])[i] if i < len(labels.get(group, [])) else f"{group}{i}"
                        self.w.add_scalar(f"evidence/{name}", STATES.index(s), step, walltime=wall)
                self.w.add_scalar("evidence/floor", ev["floor"], step, walltime=wall)
        elif kind == "end":
            self.w.flush()

    def close(self) -> None:
        self.w.close()
