"""``grd-viz evidence``: every reward edge tested on the episodes of a run's buffer."""

from __future__ import annotations

import argparse
import json
import sys

from grd_viz.cli.common import checkpoint_arg, edge_line, jsonable
from grd_viz.errors import GrdVizError
from grd_viz.learn.edges import evidence_note, states_legend
from grd_viz.learn.evaluation import ACTIONS


def add_parser(sub) -> None:
    p = sub.add_parser("evidence", help="test every reward edge of a run on the episodes of its buffer",
                       description="Test every reward edge (s->r, a->r) of a GRD run on the episodes of its replay "
                                   "buffer, each against all the others: per edge its state (confirmed, in a confirmed "
                                   "group, supported, undecided, negligible), the share of the returns' variance it "
                                   "alone explains with a 95% interval, the p of its test, and the run's detection "
                                   "floor. Without a buffer, the evidence the checkpoint stores, or (--collect N) "
                                   "evidence on N new episodes that play the checkpoint's own stochastic policy's "
                                   "actions.",
                       epilog=states_legend(markdown=False).replace("%", "%%"))
    p.add_argument("run", nargs="?", help="a run folder or its checkpoint.pt (default: the shipped model)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--collect", type=int, metavar="N", default=0,
                   help="take the evidence on N new episodes of the checkpoint's stochastic policy instead of the "
                        "buffer (for a checkpoint whose buffer is gone; it tests the edges on what this policy "
                        "visits, not on what the run trained on)")
    p.add_argument("--actions", choices=ACTIONS, default=None,
                   help="how the --collect episodes act: replayed (the default) plays, open loop, the actions the "
                        "policy took in another of its episodes, so no action reads the state it meets; policy acts "
                        "on the state, as training did, where a non-parent's noise reaches the inputs the return "
                        "depends on through the actions and can pass as a parent")
    p.add_argument("--seed", type=int, default=0, help="first env seed of the --collect episodes (default 0)")
    p.add_argument("--save", action="store_true", help="store the evidence in the checkpoint (what a shipped model "
                   "carries, since its buffer does not ship)")


def run(args: argparse.Namespace) -> int:
    from grd_viz.learn import evidence
    from grd_viz.learn.buffer import ReplayBuffer
    from grd_viz.store import runfolder

    ckpt = checkpoint_arg(args.run)
    if ckpt.masks is None:
        raise GrdVizError(f"{ckpt.path}: method {ckpt.method!r} learns no reward edges: the evidence is of a GRD run")
    settings = evidence.EvidenceSettings(folds=ckpt.config.evidence_splits,
                                         min_episodes=ckpt.config.evidence_min_episodes)
    need = max(settings.min_episodes, 12)
    if args.actions and not args.collect:
        raise GrdVizError(f"--actions {args.actions}: it says how the --collect episodes act; add --collect N")
    actions = args.actions or "replayed"
    bpath = None if args.collect else runfolder.buffer_for(ckpt.path.parent, ckpt.step)
    if args.collect:
        if args.collect < need:
            raise GrdVizError(f"--collect {args.collect}: the evidence needs at least {need} episodes")
        ev = _collected(ckpt, args.collect, args.seed, settings, actions)
        how = "replaying the actions of" if actions == "replayed" else "collected by"
        source = f"taken on {ev.episodes} episodes {how} the step-{ckpt.step} policy (seeds {args.seed}..)"
    elif bpath is not None:
        buf = ReplayBuffer(ckpt.config.buffer_size, ckpt.env.obs_dim, ckpt.env.act_dim)  # maps lazily
        try:
            buf.load(bpath)
        except (ValueError, KeyError, OSError, EOFError) as e:
            raise GrdVizError(f"{bpath}: the buffer cannot be read ({type(e).__name__}): the evidence needs "
                              f"it") from None
        ev = evidence.take(buf, (ckpt.obs_labels, ckpt.act_labels), ckpt.step, ckpt.config.seed, settings)
        if ev is None:
            raise GrdVizError(f"{bpath}: {buf.n_complete} finished episodes, fewer than the "
                              f"{need} the evidence needs: train further, or use --collect N")
        source = f"taken on {ev.episodes} episodes of {bpath.name}"
    elif ckpt.evidence is not None:
        if args.save:
            raise GrdVizError(f"{ckpt.path}: no buffer of step {ckpt.step} beside it to take new evidence on; "
                              f"it stores the evidence of step {ckpt.evidence.step}")
        kind = {"collected": "collected by its policy", "replayed": "replaying its policy's actions"}.get(
            ckpt.evidence.source, "of its buffer")
        ev, source = ckpt.evidence, (f"stored in the checkpoint (step {ckpt.evidence.step}, "
                                     f"{ckpt.evidence.episodes} episodes {kind})")
    else:
        raise GrdVizError(f"{ckpt.path}: no buffer of step {ckpt.step} beside it (buffer-{ckpt.step}.npz) and no "
                          f"evidence stored: the evidence is taken on a run's buffer, or on new episodes with "
                          f"--collect N")
    if args.save:
        _save(ckpt, ev)
    edges = ckpt.reward_edges(evidence=ev)
    if args.json:
        payload = {k: v for k, v in ev.to_payload().items() if k != "edges"}
        print(json.dumps(jsonable({"checkpoint": str(ckpt.path), "taken": source, **payload,
                                   "calibrated": ev.calibrated, "placebo_rate": ev.placebo_rate(),
                                   "edges": [e.as_dict() for e in edges]}), indent=2))
        return 0
    print(f"{ckpt.path} ({ckpt.env.id}, step {ckpt.step}): evidence {source}")
    print(evidence_note(ev) + " States: grd-viz evidence --help.")
    width = max(len(e.label) for e in edges) + 5
    print(f"{'edge':<{width}} {'state':<21} {'effect':>9}  {'95% interval':<22}  {'p':<10}learned mask")
    for e in edges:
        print(f"{e.label + ' -> r':<{width}} {edge_line(e)}  {'kept' if e.kept else 'dropped'} "
              f"(P(edge) {e.p_edge:.2f})")
    for line in ev.group_lines():
        print(line)
    if args.save:
        print(f"{ckpt.path}: evidence stored")
    return 0


def _collected(ckpt, episodes: int, seed: int, settings, actions: str):
    """Evidence on ``episodes`` new episodes of the checkpoint's stochastic policy, acting as
    ``actions`` says (evaluation.ACTIONS)."""
    import dataclasses

    from grd_viz.learn import evidence
    from grd_viz.learn.evaluation import collect
    from grd_viz.view.rollout import close_env, open_env, single_thread

    env = open_env(ckpt)
    try:
        with single_thread():
            limit = ckpt.env.max_episode_steps or 1000
            buf = collect(ckpt.agent(), env, episodes, seed, max(ckpt.config.buffer_size, episodes * limit),
                          actions)
    finally:
        close_env(env)
    ev = evidence.take(buf, (ckpt.obs_labels, ckpt.act_labels), ckpt.step, seed, settings)
    return dataclasses.replace(ev, source="collected" if actions == "policy" else "replayed")


def _save(ckpt, ev) -> None:
    from grd_viz.learn.runstate import store_evidence

    store_evidence(ckpt.path, ev)
    print(f"grd-viz: stored the evidence in {ckpt.path}", file=sys.stderr)
