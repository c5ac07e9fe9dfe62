"""One shipped model as a reader of the paper looks at it: its training, its Figure A1 episode, and
its reward edges beside the task's label truth.

    python bench/shipped_model.py models/Ant-grd-s0 [--out bench/out/Ant-grd-s0.md]

- training: the eval return (mean and std of its deterministic episodes) and corr(r~, r) at every
  evaluation of its history;
- Figure A1: the seed-0 deterministic episode of its policy (``grd-viz figure``'s): its length,
  return, sum r~, corr(r~, r) and MSE;
- each reward edge: the label truth (``grd_viz.envs.truth``), P(edge) and the greedy mask, the
  evidence the checkpoint stores (state, effect [95% interval], p, group), with the evidence's
  episodes, floor and calibration, and the state the run's own evidence gave it on its buffer at
  its last evaluation.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from grd_viz.learn.runstate import load_checkpoint  # noqa: E402
from grd_viz.view.rollout import episode  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _g(x: float) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.3g}"


def report(path: Path) -> str:
    ck = load_checkpoint(path / "checkpoint.pt" if path.is_dir() else path)
    h, truth = ck.history, ck.env.true_masks
    lines = [f"# {ck.path.parent.name}: {ck.method} on {ck.env.id} {ck.env.kwargs or ''}".rstrip(), "",
             f"step {ck.step}, {ck.counters.episodes} episodes, {ck.counters.updates} updates; "
             f"seed {ck.config.seed}", "", "## Training (its evaluations)", "",
             "| step | eval return (mean ± std) | corr(r~, r) |", "| --- | --- | --- |"]
    for i in range(len(h)):
        lines.append(f"| {int(h.step[i])} | {float(h.eval_return[i]):.0f} ± {float(h.eval_return_std[i]):.0f} | "
                     f"{_g(float(h.reward_corr[i]))} |")
    best = max(range(len(h)), key=lambda i: float(h.eval_return[i])) if len(h) else None
    if best is not None:
        lines += ["", f"best evaluation: {float(h.eval_return[best]):.0f} at step {int(h.step[best])}"]
    s = episode(ck, 0).summary
    lines += ["", "## Figure A1 (`grd-viz figure`, the seed-0 deterministic episode)", "",
              f"{s.length} steps, return {s.grounded_return:.1f}, sum r~ {_g(s.redistributed_return)}, "
              f"corr(r~, r) {_g(s.corr)}, MSE {_g(s.mse)}"]
    ev = ck.evidence
    lines += ["", "## The reward edges beside the label truth", ""]
    if ck.masks is None:
        return "\n".join(lines + [f"none: {ck.method} learns no causal structure, so it has no reward edges "
                                   "to set beside the label truth"]) + "\n"
    if ev is not None:
        lines += [f"evidence of step {ev.step}: {ev.episodes} episodes ({ev.source}), floor {ev.floor:.2g}, "
                  f"structured placebos at p < 0.05 {ev.placebo_rate():.3f}, "
                  f"{'calibrated' if ev.calibrated else 'NOT calibrated'}", ""]
    # the evidence the run took on its own buffer at its last evaluation, beside the stored one
    trained = {(e.kind, e.index): e.state for e in ck.reward_edges(history_index=len(h) - 1)} if len(h) else {}
    lines += ["| edge | label truth | P(edge) | kept | evidence | effect [95%] | p | group | on the run's buffer |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for e in ck.reward_edges():
        key = "s2r" if e.kind == "state" else "a2r"
        true = "-" if truth is None else ("parent" if truth[key][e.index] else "")
        x = e.evidence
        cells = ([x.state, f"{_g(x.effect)} [{_g(x.low)}, {_g(x.high)}]", _g(x.p), x.group or ""]
                 if x is not None else ["-", "-", "-", ""])
        lines.append(f"| {e.kind}: {e.label} | {true} | {e.p_edge:.2f} | {'yes' if e.kept else ''} | "
                     + " | ".join(cells) + f" | {trained.get((e.kind, e.index)) or '-'} |")
    if ev is not None:
        for g in ev.groups:
            if g.state == "confirmed":
                lines.append(f"\nconfirmed group {g.id}: {', '.join(g.members)} (p {_g(g.p)})")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("model", type=Path, help="a model folder or its checkpoint.pt")
    p.add_argument("--out", type=Path, default=None, help="default bench/out/<model folder>.md")
    a = p.parse_args()
    text = report(a.model)
    out = a.out or ROOT / "bench" / "out" / f"{(a.model if a.model.is_dir() else a.model.parent).name}.md"
    out.write_text(text)
    print(text)
    print(f"{out}: written")


if __name__ == "__main__":
    main()
