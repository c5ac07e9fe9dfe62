"""A folder of runs as data, for the dashboard (and anyone scripting over many checkpoints): every
checkpoint found recursively with its summary, unreadable files with their reason, run folders
with a metrics.jsonl (a live run shows up before its first checkpoint). No streamlit here.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from grd_viz.errors import GrdVizError
from grd_viz.learn.edges import LEGEND_ORDER, RewardEdge, parents
from grd_viz.learn.runstate import Checkpoint, load_checkpoint
from grd_viz.store import runfolder
from grd_viz.store.metrics import MetricsFile, read_metrics_file


@dataclass
class RunRow:
    """One line of the Runs table."""

    path: str
    env: str = ""
    method: str = ""
    seed: int | None = None
    steps: int | None = None
    final_return: float | None = None
    best_return: float | None = None
    state_parents: int | None = None
    action_parents: int | None = None
    reward_parents: str | None = None  # their labels, for a method with masks
    confirmed: int | None = None  # reward edges the stored evidence confirms, alone or in a group (None: no evidence)
    calibrated: str | None = None  # "yes", or "NO" where its structured placebos pass too often (None: no evidence)
    evidence: dict[str, list[str]] | None = None  # each evidence state's reward parents' labels
    written: str = ""  # when the checkpoint was written (its own record), else the file's date
    modified: str = ""
    error: str | None = None  # why the file could not be read (the other fields then stay empty)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def find_checkpoints(folder: str | Path) -> list[Path]:
    """Every ``*.pt`` under ``folder`` (recursively, sorted), temporary ``.tmp`` files excluded."""
    root = Path(folder)
    if not root.exists():
        raise GrdVizError(f"{root}: no such folder")
    if not root.is_dir():
        raise GrdVizError(f"{root}: is not a folder")
    found = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):  # no symlink loops
        dirnames.sort()
        found += [Path(dirpath) / f for f in filenames if f.endswith(".pt")]
    return sorted(p for p in found if p.is_file())


def _modified(p: Path) -> str:
    try:
        return datetime.fromtimestamp(p.stat().st_mtime, UTC).strftime("%Y-%m-%d %H:%M")
    except OSError:
        return ""


def summarize(ckpt: Checkpoint) -> RunRow:
    edges = ckpt.reward_edges()
    s, a = parents(edges, "state"), parents(edges, "action")
    masks = ckpt.masks is not None
    created = ckpt.created or ""
    written = created.replace("T", " ")[:16] if created else _modified(ckpt.path)
    return RunRow(path=str(ckpt.path), env=ckpt.env.id, method=ckpt.method, seed=ckpt.config.seed, steps=ckpt.step,
                  final_return=_num(ckpt.last_return), best_return=_num(ckpt.best_return),
                  state_parents=len(s) if masks else None, action_parents=len(a) if masks else None,
                  reward_parents=", ".join(e.label for e in s + a) if masks else None, written=written,
                  modified=_modified(ckpt.path), **_evidence_of(ckpt, edges))


def _evidence_of(ckpt: Checkpoint, edges: list[RewardEdge]) -> dict[str, Any]:
    """The stored evidence in short: how many reward edges it confirms (alone or in a group), and
    by state (strongest first) the reward parents the masks keep, with any it finds that they do not."""
    if ckpt.evidence is None:
        return {}
    by_state = {state: [e.label if e.kept else f"{e.label} (not kept by the mask)" for e in edges
                        if e.state == state and (e.kept or e.found)]
                for state in LEGEND_ORDER}
    return {"confirmed": sum(e.state in ("confirmed", "in a confirmed group") for e in edges), "evidence": by_state,
            "calibrated": "yes" if ckpt.evidence.calibrated else "NO"}


def row_for(path: str | Path) -> RunRow:
    """The Runs-table row of one file; an unreadable one gets its one-line reason."""
    path = Path(path)
    try:
        return summarize(load_checkpoint(path))
    except GrdVizError as e:
        reason = str(e)
        prefix = f"{path}: "
        reason = reason[len(prefix):] if reason.startswith(prefix) else reason
    except Exception as e:  # a file the loader's checks missed: one row says so, the table stays
        reason = f"cannot be read ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
    return RunRow(path=str(path), modified=_modified(path), error=reason)


def scan(folder: str | Path) -> list[RunRow]:
    return [row_for(p) for p in find_checkpoints(folder)]


def find_runs(folder: str | Path) -> list[Path]:
    """Run folders (holding a metrics.jsonl), newest first."""
    root = Path(folder)
    if not root.is_dir():
        return []
    return sorted({p.parent for p in root.rglob(runfolder.METRICS)},
                  key=lambda d: -(d / runfolder.METRICS).stat().st_mtime)


def read_metrics(run_dir: str | Path) -> list[dict[str, Any]]:
    """The readable records of a run's metrics.jsonl (see :mod:`grd_viz.store.metrics`)."""
    return read_metrics_file(Path(run_dir) / runfolder.METRICS).records


def metrics_file(run_dir: str | Path) -> MetricsFile:
    """The records and the number of lines skipped as unreadable."""
    return read_metrics_file(Path(run_dir) / runfolder.METRICS)


def within(root: str | Path, folder: str | Path) -> bool:
    """Whether ``folder`` is ``root`` or lies under it (after resolving links and '..')."""
    try:
        Path(folder).resolve().relative_to(Path(root).resolve())
    except ValueError:
        return False
    return True


def env_problem(env_id: str, kwargs: dict | None = None) -> str | None:
    """None if the env can be made here, else the one-line reason (rollouts need it; graphs do not)."""
    from grd_viz.envs.make import make_env

    try:
        make_env(env_id, kwargs or {}).close()
    except GrdVizError as e:
        return str(e)
    return None


def _num(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None
