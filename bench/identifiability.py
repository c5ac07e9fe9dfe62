"""What can return decomposition tell apart? The returns a set of reward parents explains.

    python bench/identifiability.py [RUN_DIR ...]   # default: bench/out/fidelity's runs of the default

L_rew sees each episode's return only. For a run on a synthetic env (whose reward is a sum of
x, tanh(2 x), u and u^2 terms) or on a MuJoCo task (where the same features approximate the
forward, healthy and control terms; the constant column is a healthy reward of 1 per step), this
fits the episode returns of the run's own replay buffer by least squares on the episode sums of
those features of a set of dims, and reports the share of the returns' variance each set
explains (R^2), beside the share of the per-step reward's variance the same set explains:

- ``truth``: the true reward parents (on a synthetic env R^2 = 1 on both, by construction);
- ``learned``: the parents the run's greedy masks keep at its last step;
- ``truth - p``: the truth without one parent p: 1 - R^2 is the most that the data can ever
  push for keeping p, as a share of the variance that the relative sparsity weights are shares of.

A parent whose removal costs the returns less than the sparsity's weight cannot be told from its
absence by return decomposition; a smaller set with R^2 near 1 (parents of parents, dims that
integrate a parent) is an equally good explanation of every return in the buffer.
With ``--cheetah RUN`` (a HalfCheetah-v5 run with a saved buffer) it adds what the label truth
of that task leaves out: gymnasium's forward reward is the root's x displacement over the step
over dt, a function of (s_t, a_t) through the step's dynamics, so s_t's ``rootx velocity`` alone
does not hold all of it. Per step it reports the share of the forward reward's variance that
least squares on s_t's rootx velocity, on s_{t+1}'s, and on all of (s_t, a_t) explains.
Writes ``bench/out/identifiability.md``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from grd_viz.learn.buffer import ReplayBuffer  # noqa: E402
from grd_viz.learn.runstate import load_checkpoint  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "out"


def episodes(run: Path):
    """(checkpoint, [(obs (T, d_s), act (T, d_a), dense r (T,), R)]) of a run's saved buffer."""
    ck = load_checkpoint(run / "checkpoint.pt")
    buffers = sorted(run.glob("buffer-*.npz"), key=lambda p: int(p.stem.split("-")[1]))
    if not buffers:
        raise SystemExit(f"{run}: no saved replay buffer (train with --save-buffer)")
    buf = ReplayBuffer(ck.config.buffer_size, len(ck.obs_labels), len(ck.act_labels))  # untouched rows cost nothing
    buf.load(buffers[-1])
    out = []
    for start, length, ret in buf.episodes.values():
        rows = (start + np.arange(length)) % buf.capacity
        out.append((buf.obs[rows].astype(np.float64), buf.act[rows].astype(np.float64),
                    buf.dense[rows].astype(np.float64), float(ret)))
    return ck, out


def features(obs, act, dims, acts):
    """Per step: x, tanh(2 x) of each dim, u, u^2 of each action, and 1."""
    cols = [obs[:, dims], np.tanh(2 * obs[:, dims]), act[:, acts], act[:, acts] ** 2, np.ones((len(obs), 1))]
    return np.column_stack(cols)


def r2(eps, dims, acts) -> tuple[float, float]:
    """(R^2 of the returns on the episode sums, R^2 of the per-step reward on the same features)."""
    per_ep = np.array([features(o, a, dims, acts).sum(0) for o, a, _, _ in eps])
    ret = np.array([r for *_, r in eps])
    coef, *_ = np.linalg.lstsq(per_ep, ret, rcond=None)
    r2_ret = 1 - np.var(ret - per_ep @ coef) / np.var(ret)
    x = np.vstack([features(o, a, dims, acts) for o, a, _, _ in eps])
    y = np.concatenate([d for _, _, d, _ in eps])
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    return float(r2_ret), float(1 - np.var(y - x @ coef) / np.var(y))


def analyse(run: Path) -> list[str]:
    ck, eps = episodes(run)
    truth = ck.env.true_masks
    if truth is None:
        raise SystemExit(f"{run}: its env records no true reward parents")
    s_true = [i for i, m in enumerate(truth["s2r"]) if m]
    a_true = [i for i, m in enumerate(truth["a2r"]) if m]
    g = ck.masks["greedy"]
    s_kept = [i for i, m in enumerate(g["s2r"].tolist()) if m]
    a_kept = [i for i, m in enumerate(g["a2r"].tolist()) if m]
    names = lambda d, a: ", ".join([ck.obs_labels[i] for i in d] + [ck.act_labels[i] for i in a]) or "-"  # noqa: E731
    rows = [("truth", s_true, a_true), (f"learned at {ck.step}", s_kept, a_kept)]
    rows += [(f"truth - {ck.obs_labels[i]}", [j for j in s_true if j != i], a_true) for i in s_true]
    rows += [(f"truth - {ck.act_labels[i]}", s_true, [j for j in a_true if j != i]) for i in a_true]
    rows += [("truth - every action", s_true, [])]
    lines = [f"### {run.name} ({len(eps)} episodes in its buffer)", "",
             "| set | dims | share of Var(R) unexplained | share of Var(r_t) unexplained |",
             "| --- | --- | --- | --- |"]
    for name, d, a in rows:
        ret, step = r2(eps, d, a)
        lines.append(f"| {name} | {names(d, a)} | {max(0.0, 1 - ret):.2e} | {max(0.0, 1 - step):.2e} |")
    return lines + [""]


def _r2(x: np.ndarray, y: np.ndarray) -> float:
    x = np.column_stack([x, np.ones(len(y))])
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    return float(1 - np.var(y - x @ coef) / np.var(y))


def cheetah(run: Path) -> list[str]:
    buffers = sorted(run.glob("buffer-*.npz"), key=lambda p: int(p.stem.split("-")[1]))
    if not buffers:
        raise SystemExit(f"{run}: no saved replay buffer")
    with np.load(buffers[-1]) as z:
        obs, act, nxt, r = (z[k].astype(np.float64) for k in ("obs", "act", "next_obs", "dense"))
    fwd = r + 0.1 * (act ** 2).sum(1)  # HalfCheetah-v5: reward = forward - 0.1 |a|^2
    v = 8  # rootx velocity
    rows = [("s_t's rootx velocity (the label truth)", _r2(obs[:, [v]], fwd)),
            ("s_{t+1}'s rootx velocity", _r2(nxt[:, [v]], fwd)),
            ("all of s_t and a_t, linear", _r2(np.column_stack([obs, act]), fwd)),
            ("s_t's and s_{t+1}'s rootx velocity", _r2(np.column_stack([obs[:, v], nxt[:, v]]), fwd))]
    lines = [f"### HalfCheetah-v5's forward reward per step ({run.name}, {len(r)} transitions of its buffer)", "",
             "| regressors | share of Var(forward reward_t) explained |", "| --- | --- |"]
    return lines + [f"| {name} | {x:.4f} |" for name, x in rows] + [""]


def default_runs(folder: Path) -> list[Path]:
    """The fidelity bench's runs of the default L_sp: the synthetic ``*-default-*`` runs, and each
    MuJoCo run with a saved buffer (there the default is the authors' form, one run under either name)."""
    synthetic = sorted(p for p in folder.glob("*-default-s*")
                       if p.is_dir() and p.name.startswith(("grd_viz_", "RandomMDP-")))
    mujoco = sorted(p for p in folder.glob("*-v5-*-s*") if p.is_dir() and any(p.glob("buffer-*.npz")))
    return synthetic + mujoco


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="*", type=Path)
    ap.add_argument("--cheetah", type=Path, metavar="RUN", help="a HalfCheetah-v5 run folder with a saved buffer")
    a = ap.parse_args()
    runs = a.runs or default_runs(OUT / "fidelity")
    lines = ["# What return decomposition can tell apart", "",
             "`python bench/identifiability.py`: per run, the share of the episode returns' variance (and of the",
             "per-step reward's) that least squares on a set of dims' x, tanh(2x), u, u^2 leaves unexplained.", ""]
    for run in runs:
        lines += analyse(run)
    if a.cheetah:
        lines += cheetah(a.cheetah)
    text = "\n".join(lines)
    (OUT / "identifiability.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    sys.exit(main())
