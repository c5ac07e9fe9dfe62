"""``grd-viz info``: what a checkpoint holds."""

from __future__ import annotations

import argparse
import json

from grd_viz.cli.common import checkpoint_arg, edge_line, fmt, jsonable
from grd_viz.learn.edges import evidence_note
from grd_viz.learn.edges import parents as reward_parents


def add_parser(sub) -> None:
    p = sub.add_parser("info", help="print what a checkpoint holds")
    p.add_argument("checkpoint", nargs="?", help="path to a checkpoint.pt (default: the shipped model)")
    p.add_argument("--json", action="store_true", help="machine-readable output")


def run(args: argparse.Namespace) -> int:
    ckpt = checkpoint_arg(args.checkpoint)
    h = ckpt.history
    edges = ckpt.reward_edges()
    if ckpt.masks is None:
        parents = compact = None  # a method without masks has no reward parents to list
    else:
        parents = {kind: [jsonable(e.as_dict()) for e in reward_parents(edges, kind)] for kind in ("state", "action")}
        compact = ckpt.policy_state()
    updates = ckpt.counters.updates
    info = {
        "checkpoint": str(ckpt.path), "env": ckpt.env.id, "env_kwargs": ckpt.env.kwargs, "method": ckpt.method,
        "step": ckpt.step, "episodes": ckpt.counters.episodes, "updates": updates, "seed": ckpt.config.seed,
        "obs_dim": ckpt.env.obs_dim, "act_dim": ckpt.env.act_dim,
        "last_eval_return": ckpt.last_return, "best_eval_return": ckpt.best_return,
        "evaluations": [{"step": int(s), "return": float(r), "reward_corr": jsonable(c)}
                        for s, r, c in zip(h.step.tolist(), h.eval_return.tolist(), h.reward_corr.tolist())],
        "reward_parents": parents, "compact_policy_state": compact,
        "evidence": None if ckpt.evidence is None else {"step": ckpt.evidence.step, "episodes": ckpt.evidence.episodes,
                                                        "source": ckpt.evidence.source,
                                                        "floor": jsonable(ckpt.evidence.floor)},
        "versions": ckpt.versions, "created": ckpt.created,
    }
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"checkpoint  {info['checkpoint']}  (written {info['created']}, grd-viz {info['versions']['grd_viz']})")
    print(f"env         {info['env']} {info['env_kwargs'] or ''}  obs {info['obs_dim']}, act {info['act_dim']}")
    print(f"method      {info['method']}   seed {info['seed']}   step {info['step']}   episodes {info['episodes']}   "
          f"updates {updates}")
    if updates == 0:
        print("            never updated: the models are as initialised (the run stopped in its warm-up)")
    print(f"eval return last {fmt(info['last_eval_return'])}   best {fmt(info['best_eval_return'])}")
    evals = info["evaluations"]
    if evals:
        shown = evals[-10:]
        print(f"evaluations ({'all ' + str(len(evals)) if len(shown) == len(evals) else f'last 10 of {len(evals)}'}):")
        for e in shown:
            print(f"  step {e['step']:>9}  return {e['return']:>10.2f}  corr(r~, r) {fmt(e['reward_corr'], 3)}")
    if parents is None:
        print("masks       none (this method learns no causal structure)")
    else:
        for kind, dim in (("state", ckpt.env.obs_dim), ("action", ckpt.env.act_dim)):
            items = ", ".join(f"{p['label']} ({p['p_edge']:.2f})" for p in parents[kind]) or "-"
            print(f"reward parents ({kind}, {len(parents[kind])}/{dim}, P(edge), a training quantity): {items}")
        if ckpt.evidence is not None:
            print(f"evidence of the reward parents (grd-viz evidence for every edge): {evidence_note(ckpt.evidence)}")
            for e in edges:
                if e.kept and e.evidence is not None:
                    print(f"  {e.label:<26} {edge_line(e)}")
        else:
            print("evidence    none stored: grd-viz evidence RUN takes it on the run's buffer")
        print(f"policy state c^(s->pi) ({len(compact or [])}/{ckpt.env.obs_dim}): {', '.join(compact or []) or '-'}")
    return 0
