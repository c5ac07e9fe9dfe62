"""A sweep read back from its folder (finished or still running): learning curves per group as mean
and spread over seeds, the final-return table, and how often each reward edge is kept across
seeds. No Ray, no streamlit: the dashboard's Sweep page and bench/learning.py draw these."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from grd_viz.errors import GrdVizError
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.store import runfolder
from grd_viz.sweep.spec import MANIFEST, read_manifest
from grd_viz.view.catalog import read_metrics


@dataclass
class TrialResult:
    name: str
    env: str
    method: str
    seed: int
    group: str
    steps: int                       # the trial's budget
    point: dict = field(default_factory=dict)  # its grid point
    evals: list[dict] = field(default_factory=list)   # eval records of metrics.jsonl
    checkpoint: object | None = None  # the loaded checkpoint, or None
    problem: str | None = None        # why the checkpoint could not be read

    @property
    def label(self) -> str:
        """Its group as a reader names it within one env: the method and the grid point."""
        return " · ".join([self.method, *(f"{k}={v}" for k, v in sorted(self.point.items()))])

    @property
    def last_step(self) -> int:
        return self.evals[-1]["step"] if self.evals else 0

    @property
    def finished(self) -> bool:
        return self.checkpoint is not None and self.checkpoint.step >= self.steps


@dataclass
class SweepResults:
    folder: Path
    manifest: dict
    trials: list[TrialResult]

    @property
    def envs(self) -> list[str]:
        return list(dict.fromkeys(t.env for t in self.trials))

    def groups(self, env: str | None = None) -> dict[str, list[TrialResult]]:
        out: dict[str, list[TrialResult]] = {}
        for t in self.trials:
            if env is None or t.env == env:
                out.setdefault(t.group, []).append(t)
        return out


def find_sweeps(root: str | Path, max_depth: int = 3) -> list[Path]:
    """Folders at or under ``root`` (to ``max_depth`` levels) that hold a sweep manifest."""
    root = Path(root)
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        depth = len(Path(dirpath).relative_to(root).parts)
        if MANIFEST in filenames and read_manifest(dirpath) is not None:
            found.append(Path(dirpath))
            dirnames[:] = []  # a sweep's trials are not sweeps
        elif depth >= max_depth:
            dirnames[:] = []
        dirnames.sort()
    return found


def load(folder: str | Path, load_ckpt=load_checkpoint) -> SweepResults:
    """The sweep in ``folder``; ``load_ckpt`` reads each trial's checkpoint (the dashboard passes its
    cached loader). A trial without a readable checkpoint keeps its metrics and the reason."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    if manifest is None:
        raise GrdVizError(f"{folder}: no sweep here (no readable {MANIFEST}); grd-viz sweep --out {folder} makes one")
    trials = []
    for t in manifest["trials"]:
        try:
            r = TrialResult(str(t["name"]), str(t["env"]), str(t["method"]), int(t["seed"]), str(t["group"]),
                            int(t.get("steps", 0)), dict(t.get("point") or {}))
        except (KeyError, TypeError, ValueError):
            continue
        d = folder / r.name
        r.evals = [e for e in read_metrics(d) if e.get("kind") == "eval" and isinstance(e.get("step"), int)
                   and isinstance(e.get("eval_return"), (int, float))]
        ck = d / runfolder.CHECKPOINT
        if ck.exists():
            try:
                r.checkpoint = load_ckpt(ck)
            except GrdVizError as e:
                r.problem = str(e)
        else:
            r.problem = "no checkpoint yet"
        trials.append(r)
    return SweepResults(folder, manifest, trials)


def curves(trials: list[TrialResult]) -> dict[str, np.ndarray]:
    """A group's eval return over training: at each eval step, the mean and std over the seeds that
    reached it, and how many did (``step``, ``mean``, ``std``, ``n``)."""
    by_step: dict[int, list[float]] = {}
    for t in trials:
        for e in t.evals:
            by_step.setdefault(e["step"], []).append(float(e["eval_return"]))
    steps = sorted(by_step)
    vals = [np.array(by_step[s]) for s in steps]
    return {"step": np.array(steps), "mean": np.array([v.mean() for v in vals]),
            "std": np.array([v.std() for v in vals]), "n": np.array([len(v) for v in vals])}


def final_table(res: SweepResults) -> list[dict]:
    """Per group: the final eval return (the last eval of each finished seed) as mean ± std, with
    the number of seeds finished and in all; the mean corr(r~, r) at the end where there is one."""
    rows = []
    for group, trials in res.groups().items():
        done = [t for t in trials if t.finished and t.evals]
        finals = np.array([t.evals[-1]["eval_return"] for t in done], np.float64)
        corr = [t.evals[-1].get("reward_corr") for t in done]
        corr = [c for c in corr if isinstance(c, (int, float)) and math.isfinite(c)]
        rows.append({"env": trials[0].env, "method": trials[0].method, "group": group, "label": trials[0].label,
                     "seeds": len(trials),
                     "finished": len(done), "mean": float(finals.mean()) if len(done) else math.nan,
                     "std": float(finals.std()) if len(done) else math.nan,
                     "corr": float(np.mean(corr)) if corr else math.nan,
                     "at_step": max((t.last_step for t in trials), default=0)})
    return rows


def edge_agreement(res: SweepResults, env: str, by: str = "mask") -> tuple[list[str], list[str], np.ndarray, list[int]]:
    """How often each reward edge is kept across seeds, for the groups of ``env`` whose trials have
    learned masks: (group labels (method and grid point), edge labels (state dims, then actions),
    fraction kept (groups x
    edges), seeds counted per group). ``by="mask"``: the greedy s->r and a->r masks of each trial's
    checkpoint; ``by="evidence"``: the edges its stored evidence confirms, alone or in a group (trials with
    evidence only)."""
    groups, rows, counts, labels = [], [], [], None
    for _group, trials in res.groups(env).items():
        masks = [t.checkpoint for t in trials if t.checkpoint is not None and t.checkpoint.masks is not None
                 and (by == "mask" or t.checkpoint.evidence is not None)]
        if not masks:
            continue
        if labels is None:
            labels = [*masks[0].obs_labels, *masks[0].act_labels]
        rows_of = [c.reward_edges() for c in masks]
        if by == "mask":
            kept = np.array([[e.kept for e in r] for r in rows_of])
        else:
            kept = np.array([[e.state in ("confirmed", "in a confirmed group") for e in r] for r in rows_of])
        groups.append(trials[0].label)
        rows.append(kept.mean(axis=0))
        counts.append(len(masks))
    return groups, labels or [], np.array(rows) if rows else np.zeros((0, 0)), counts
