"""Two checkpoints of one task side by side, by the fidelity measures: which model is better?

    python bench/models.py OLD.pt NEW.pt [--names old new] [--out bench/out/models.md]

For each: the eval return and corr(r~, r) at 100k and at its last evaluation; the reward parents
its greedy masks keep at each evaluation, scored against the task's label truth (recall of the
state parents, how many of the actions, and at how many evaluations every action is kept or none);
and, on the seed-0 evaluation episode of its own policy, corr(r~_t, r_t) beside
corr(r~_t, r_{t-1}) (a reward model that reads the velocity in s_t runs one step behind r_t).
Histories written before greedy masks were stored are read as P(edge) >= 0.5.
"""

from __future__ import annotations

import argparse
import os
import shlex
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from grd_viz.learn.runstate import load_checkpoint  # noqa: E402
from grd_viz.view.rollout import episode  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def greedy_history(ck) -> list[dict[str, np.ndarray]]:
    h = ck.history
    if h.greedy:
        return [{k: h.greedy[k][i].numpy() > 0 for k in ("s2r", "a2r")} for i in range(len(h.step))]
    return [{k: h.probs[k][i].float().numpy() >= 0.5 for k in ("s2r", "a2r")} for i in range(len(h.step))]


def measures(path: Path) -> dict:
    ck = load_checkpoint(path)
    truth = ck.env.true_masks
    if truth is None and not ck.env.kwargs:  # written before checkpoints recorded the truth
        from grd_viz.config import task_name
        from grd_viz.envs.truth import true_reward_parents

        truth = true_reward_parents(task_name(ck.env.id), ck.obs_labels, ck.act_labels)
    if truth is None:
        raise SystemExit(f"{path}: its env records no true reward parents")
    s_true, a_true = np.asarray(truth["s2r"]) > 0, np.asarray(truth["a2r"]) > 0
    h = ck.history
    steps = h.step.tolist()
    g = greedy_history(ck)
    at = lambda step: steps.index(step) if step in steps else None  # noqa: E731
    i100, last = at(100_000), len(steps) - 1
    n_act = [int((x["a2r"] & a_true).sum()) for x in g]
    ep = episode(ck, seed=0)
    r, rt = ep.grounded, ep.redistributed
    return {
        "step": steps[last],
        "return_100k": float(h.eval_return[i100]) if i100 is not None else None,
        "return_last": float(h.eval_return[last]),
        "corr_100k": float(h.reward_corr[i100]) if i100 is not None else None,
        "corr_last": float(h.reward_corr[last]),
        "state_recall_every_eval": all(bool((x["s2r"] & s_true).sum() == s_true.sum()) for x in g),
        "states_kept_last": int(g[last]["s2r"].sum()),
        "actions_kept_last": n_act[last],
        "evals_all_actions": sum(n == a_true.sum() for n in n_act),
        "evals_no_action": sum(n == 0 for n in n_act),
        "evals": len(steps),
        "first_all_actions": next((s for s, n in zip(steps, n_act) if n == a_true.sum()), None),
        "lag0": float(np.corrcoef(rt, r)[0, 1]),
        "lag1": float(np.corrcoef(rt[1:], r[:-1])[0, 1]),
        "n_actions": int(a_true.sum()), "n_states": len(s_true),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoints", nargs=2, type=Path)
    ap.add_argument("--names", nargs=2, default=["old", "new"])
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "models.md")
    a = ap.parse_args()
    m = [measures(p) for p in a.checkpoints]
    fmt = lambda x, f="{:.0f}": "-" if x is None else f.format(x)  # noqa: E731
    rows = [("last evaluation", lambda d: f"{d['step']}"),
            ("eval return at 100k", lambda d: fmt(d["return_100k"])),
            ("eval return at the last evaluation", lambda d: fmt(d["return_last"])),
            ("corr(r~, r) at 100k", lambda d: fmt(d["corr_100k"], "{:.3f}")),
            ("corr(r~, r) at the last evaluation", lambda d: fmt(d["corr_last"], "{:.3f}")),
            ("the labelled state parents kept at every evaluation",
             lambda d: "yes" if d["state_recall_every_eval"] else "no"),
            ("state dims kept at the last evaluation", lambda d: f"{d['states_kept_last']} of {d['n_states']}"),
            ("actions kept at the last evaluation", lambda d: f"{d['actions_kept_last']} of {d['n_actions']}"),
            ("evaluations keeping every action", lambda d: f"{d['evals_all_actions']} of {d['evals']}"
             + (f" (first at {d['first_all_actions']})" if d["first_all_actions"] else "")),
            ("evaluations keeping no action", lambda d: f"{d['evals_no_action']} of {d['evals']}"),
            ("seed-0 episode: corr(r~_t, r_t)", lambda d: f"{d['lag0']:.3f}"),
            ("seed-0 episode: corr(r~_t, r_{t-1})", lambda d: f"{d['lag1']:.3f}")]
    cmd = shlex.join(["python", "bench/models.py", *map(str, a.checkpoints), "--names", *a.names])
    lines = [f"`{cmd}`", "",
             f"| measure | {a.names[0]} | {a.names[1]} |", "| --- | --- | --- |"]
    lines += [f"| {name} | {f(m[0])} | {f(m[1])} |" for name, f in rows]
    a.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
