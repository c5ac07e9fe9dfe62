"""``grd-viz evidence``: every reward edge tested on held-out episodes of a run's buffer."""

from __future__ import annotations

import argparse
import json
import sys

from grd_viz.cli.common import checkpoint_arg, num
from grd_viz.errors import GrdVizError


def add_parser(sub) -> None:
    p = sub.add_parser("evidence", help="test every reward edge of a run on held-out episodes of its buffer",
                       description="Test every reward edge (s->r, a->r) of a GRD run on held-out episodes of its "
                                   "replay buffer: per edge its state (confirmed, supported, undecided, negligible), "
                                   "the share of the returns' variance it alone explains with a 90%% interval, a "
                                   "one-sided p, and the run's detection floor. Without a buffer, the evidence the "
                                   "checkpoint stores, or (--collect N) evidence on N episodes of the checkpoint's "
                                   "own stochastic policy.")
    p.add_argument("run", nargs="?", help="a run folder or its checkpoint.pt (default: the shipped model)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--collect", type=int, metavar="N", default=0,
                   help="take the evidence on N new episodes of the checkpoint's stochastic policy instead of the "
                        "buffer (for a checkpoint whose buffer is gone; it tests the edges on what this policy "
                        "visits, not on what the run trained on)")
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
    settings = evidence.EvidenceSettings(splits=ckpt.config.evidence_splits,
                                         min_episodes=ckpt.config.evidence_min_episodes)
    need = max(settings.min_episodes, 12)
    bpath = None if args.collect else runfolder.buffer_for(ckpt.path.parent, ckpt.step)
    if args.collect:
        if args.collect < need:
            raise GrdVizError(f"--collect {args.collect}: the evidence needs at least {need} episodes")
        ev = _collected(ckpt, args.collect, args.seed, settings)
        source = f"taken on {ev.episodes} episodes collected by the step-{ckpt.step} policy (seeds {args.seed}..)"
    elif bpath is not None:
        buf = ReplayBuffer(ckpt.config.buffer_size, ckpt.env.obs_dim, ckpt.env.act_dim)  # maps lazily
        try:
            buf.load(bpath)
        except (ValueError, KeyError, OSError, EOFError) as e:
            raise GrdVizError(f"{bpath}: the buffer cannot be read ({type(e).__name__}): the evidence needs it") from None
        ev = evidence.take(buf, (ckpt.obs_labels, ckpt.act_labels), ckpt.step, ckpt.config.seed, settings)
        if ev is None:
            raise GrdVizError(f"{bpath}: {buf.n_complete} finished episodes, fewer than the "
                              f"{need} the evidence needs: train further, or use --collect N")
        source = f"taken on {ev.episodes} episodes of {bpath.name}"
    elif ckpt.evidence is not None:
        if args.save:
            raise GrdVizError(f"{ckpt.path}: no buffer of step {ckpt.step} beside it to take new evidence on; "
                              f"it stores the evidence of step {ckpt.evidence.step}")
        kind = "collected by its policy" if ckpt.evidence.source == "collected" else "of its buffer"
        ev, source = ckpt.evidence, (f"stored in the checkpoint (step {ckpt.evidence.step}, "
                                     f"{ckpt.evidence.episodes} episodes {kind})")
    else:
        raise GrdVizError(f"{ckpt.path}: no buffer of step {ckpt.step} beside it (buffer-{ckpt.step}.npz) and no "
                          f"evidence stored: the evidence is taken on a run's buffer, or on new episodes with --collect N")
    if args.save:
        _save(ckpt, ev)
    if args.json:
        print(json.dumps({"checkpoint": str(ckpt.path), "taken": source, **_jsonable(ev.to_payload())}, indent=2))
        return 0
    print(f"{ckpt.path} ({ckpt.env.id}, step {ckpt.step}): evidence {source}")
    print(f"detection floor {ev.floor:.2e} of the returns' variance (the share this run detects 4 times in 5); "
          f"held-out unexplained {ev.unexplained:.2e}; placebos below p 0.05: {_rate(ev.placebo_p)}")
    width = max(len(e.label) for e in ev.edges) + 5
    print(f"{'edge':<{width}} {'state':<13} {'effect':>10}  {'90% interval':<23} {'p':>9}  learned mask")
    greedy = {"state": ckpt.masks["greedy"]["s2r"].tolist(), "action": ckpt.masks["greedy"]["a2r"].tolist()}
    probs = {"state": ckpt.masks["probs"]["s2r"].tolist(), "action": ckpt.masks["probs"]["a2r"].tolist()}
    for e in ev.edges:
        state = e.state + (" (group)" if e.group else "")
        kept = "kept" if greedy[e.kind][e.index] > 0.5 else "dropped"
        print(f"{e.label + ' -> r':<{width}} {state:<13} {e.effect:>10.2e}  [{e.low:>9.2e}, {e.high:>9.2e}]  "
              f"{e.p:>9.2g}  {kept} (P(edge) {probs[e.kind][e.index]:.2f})")
    if ev.group_p == ev.group_p:
        lo, hi = ev.group_effect[1], ev.group_effect[2]
        print(f"the actions not confirmed alone, together: p {ev.group_p:.2g}, effect {ev.group_effect[0]:.2e} "
              f"[{lo:.2e}, {hi:.2e}]" + (": confirmed as a group" if ev.group_p < 0.05 else ""))
    if args.save:
        print(f"{ckpt.path}: evidence stored")
    return 0


def _collected(ckpt, episodes: int, seed: int, settings):
    """Evidence on ``episodes`` new episodes of the checkpoint's stochastic policy."""
    import dataclasses

    from grd_viz.learn import evidence
    from grd_viz.learn.evaluation import collect
    from grd_viz.view.rollout import close_env, open_env, single_thread

    env = open_env(ckpt)
    try:
        with single_thread():
            limit = ckpt.env.max_episode_steps or 1000
            buf = collect(ckpt.agent(), env, episodes, seed, max(ckpt.config.buffer_size, episodes * limit))
    finally:
        close_env(env)
    ev = evidence.take(buf, (ckpt.obs_labels, ckpt.act_labels), ckpt.step, seed, settings)
    return dataclasses.replace(ev, source="collected")


def _rate(ps: list[float]) -> str:
    k = sum(p < 0.05 for p in ps)
    return f"{k} of {len(ps)}"


def _jsonable(d):
    if isinstance(d, dict):
        return {k: _jsonable(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_jsonable(v) for v in d]
    return num(d) if isinstance(d, float) else d


def _save(ckpt, ev) -> None:
    from grd_viz.learn.runstate import store_evidence

    store_evidence(ckpt.path, ev)
    print(f"grd-viz: stored the evidence in {ckpt.path}", file=sys.stderr)
