"""``grd-viz info``: what a checkpoint holds."""

from __future__ import annotations

import argparse
import json

from grd_viz.cli.common import checkpoint_arg, fmt, num


def add_parser(sub) -> None:
    p = sub.add_parser("info", help="print what a checkpoint holds")
    p.add_argument("checkpoint", nargs="?", help="path to a checkpoint.pt (default: the shipped model)")
    p.add_argument("--json", action="store_true", help="machine-readable output")


def run(args: argparse.Namespace) -> int:
    ckpt = checkpoint_arg(args.checkpoint)
    h = ckpt.history
    masks = ckpt.masks
    if masks is None:
        parents = compact = None  # a method without masks has no reward parents to list
    else:
        probs = {k: masks["probs"][k].tolist() for k in ("s2r", "a2r")}
        s_idx, a_idx = ckpt.reward_parent_indices()
        ev = {(e.kind, e.index): e for e in ckpt.evidence.edges} if ckpt.evidence is not None else {}

        def parent(kind, i, label, p):
            out = {"label": label, "p_edge": round(p, 4)}
            if (kind, i) in ev:
                e = ev[(kind, i)]
                out["evidence"] = {"state": e.state, "effect": num(e.effect), "effect_low": num(e.low),
                                   "effect_high": num(e.high), "p": num(e.p)}
            return out

        parents = {"state": [parent("state", i, ckpt.obs_labels[i], probs["s2r"][i]) for i in s_idx],
                   "action": [parent("action", i, ckpt.act_labels[i], probs["a2r"][i]) for i in a_idx]}
        compact = ckpt.policy_state()
    updates = ckpt.counters.updates
    info = {
        "checkpoint": str(ckpt.path), "env": ckpt.env.id, "env_kwargs": ckpt.env.kwargs, "method": ckpt.method,
        "step": ckpt.step, "episodes": ckpt.counters.episodes, "updates": updates, "seed": ckpt.config.seed,
        "obs_dim": ckpt.env.obs_dim, "act_dim": ckpt.env.act_dim,
        "last_eval_return": ckpt.last_return, "best_eval_return": ckpt.best_return,
        "evaluations": [{"step": int(s), "return": float(r), "reward_corr": num(c)}
                        for s, r, c in zip(h.step.tolist(), h.eval_return.tolist(), h.reward_corr.tolist())],
        "reward_parents": parents, "compact_policy_state": compact,
        "evidence": None if ckpt.evidence is None else {"step": ckpt.evidence.step, "episodes": ckpt.evidence.episodes,
                                                        "source": ckpt.evidence.source, "floor": num(ckpt.evidence.floor)},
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
            e = info["evidence"]
            print(f"evidence of the reward parents (step {e['step']}, {e['episodes']} episodes"
                  f"{' collected by its policy' if e['source'] == 'collected' else ''}, detection "
                  f"floor {e['floor']:.2e} of the returns' variance; grd-viz evidence for every edge):")
            for kind in ("state", "action"):
                for p in parents[kind]:
                    x = p.get("evidence")
                    if x is not None:
                        print(f"  {p['label']:<26} {x['state']:<13} effect {x['effect']:.2e} "
                              f"[{x['effect_low']:.2e}, {x['effect_high']:.2e}]  p {x['p']:.2g}")
        else:
            print("evidence    none stored: grd-viz evidence RUN takes it on the run's buffer")
        print(f"policy state c^(s->pi) ({len(compact or [])}/{ckpt.env.obs_dim}): {', '.join(compact or []) or '-'}")
    return 0
