"""``grd-viz replay``: a policy rolled out and streamed to Rerun."""

from __future__ import annotations

import argparse
import sys

from grd_viz.cli.common import (
    add_env_module_flag,
    checkpoint_arg,
    non_negative,
    rerun_io,
    trust_typed_env,
)
from grd_viz.errors import GrdVizError
from grd_viz.view import sinks
from grd_viz.view.replay.options import ReplayOptions

D = ReplayOptions()  # the replay's defaults, read by its flags


def add_parser(sub) -> None:
    p = sub.add_parser("replay", help="roll a policy out and stream rewards and frames to Rerun",
                       description="Roll the checkpoint's policy out and stream, per step, the grounded and the "
                                   "redistributed reward beside the rendered frame to Rerun (Figure A1, alive).")
    p.add_argument("checkpoint", nargs="?", help="path to a checkpoint.pt (default: the shipped model)")
    sinks.add_sink_args(p, default_save="replay.rrd")
    p.add_argument("--episodes", type=int, default=D.episodes, help=f"episodes to replay (default {D.episodes})")
    p.add_argument("--seed", type=non_negative, default=D.seed,
                   help="seed of the first episode's reset; episode k uses seed+k")
    p.add_argument("--width", type=int, default=D.width, help=f"frame width (default {D.width})")
    p.add_argument("--height", type=int, default=D.height, help=f"frame height (default {D.height})")
    p.add_argument("--render-every", type=int, default=D.render_every, metavar="K",
                   help=f"render every K-th step (default {D.render_every})")
    p.add_argument("--no-render", action="store_true", help="log no frames (rewards and states only)")
    p.add_argument("--scene3d", action="store_true", help="log the MuJoCo scene in 3D (geoms once, body poses "
                   "per step) instead of rendering images")
    p.add_argument("--max-steps", type=int, default=D.max_steps,
                   help="cut each episode after this many steps (0: the env's)")
    p.add_argument("--no-contributions", action="store_true", help="skip the gradient x input attribution")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--jpeg-quality", type=int, default=D.jpeg_quality, help="JPEG quality of the frames, 1-100 "
                   f"(default {D.jpeg_quality}: small files, still clear)")
    p.add_argument("--compare", nargs="+", default=[], metavar="CKPT",
                   help="also log the redistributed reward of these checkpoints (same env) on the same episodes")
    p.add_argument("--env", default=None, help="replay on this env id instead of the checkpoint's (spaces checked)")
    p.add_argument("--video", metavar="FILE.mp4", default=None,
                   help="also write the episodes as a video, r_t and r~_t drawn under each frame")
    model = p.add_argument_group("what the learned model believes (GRD checkpoints)")
    model.add_argument("--dynamics", action="store_true",
                       help="also log the dynamics model's prediction of every state dim, in a second tab")
    model.add_argument("--open-tab", choices=["rewards", "dynamics"], default="rewards",
                       help="the viewer's tab to show first (default rewards: the frame and Figure A1; "
                            "dynamics implies --dynamics)")
    model.add_argument("--imagine", type=non_negative, default=D.imagine, metavar="H",
                       help="with --dynamics: imagine H steps ahead under the learned dynamics and the policy from "
                            f"every H-th real state (default {D.imagine}; 0: none)")
    model.add_argument("--cut", action="append", default=[], metavar="EDGE",
                       help='score the episode with this kept edge cut as well: s2r:LABEL, a2r:LABEL, s2s:SRC->TGT '
                            'or a2s:SRC->TGT, by label or index (--cut s2r:"rootx velocity"); repeatable')
    model.add_argument("--add", action="append", default=[], metavar="EDGE",
                       help="the same with an edge the model dropped put back; repeatable")
    model.add_argument("--set", action="append", default=[], metavar="LABEL=VALUE",
                       help='hold a state or action input of the model at a value (--set "rootx velocity=0"); '
                            "repeatable")
    model.add_argument("--at", type=non_negative, default=None, metavar="T",
                       help="apply --set at step T of each episode only (default: every step)")
    add_env_module_flag(p)


def run(args: argparse.Namespace) -> int:
    trust_typed_env(args.env)
    rio = rerun_io()
    from grd_viz.view.replay.run import Replay

    opts = ReplayOptions(episodes=args.episodes, seed=args.seed, width=args.width, height=args.height,
                         progress=not args.no_progress, render_every=args.render_every, render=not args.no_render,
                         scene3d=args.scene3d, max_steps=args.max_steps, contributions=not args.no_contributions,
                         jpeg_quality=args.jpeg_quality, env_id=args.env,
                         dynamics=args.dynamics or args.open_tab == "dynamics", imagine=args.imagine,
                         active_tab=1 if args.open_tab == "dynamics" else None, video=args.video)
    opts.check()
    if args.video:
        from grd_viz.store.atomic import check_output

        check_output(args.video, "--video")
    ckpt = checkpoint_arg(args.checkpoint)
    opts.edits = _edits(args, ckpt)
    compare = [checkpoint_arg(c) for c in args.compare]
    sink = sinks.sink_from_args(args, default_save="replay.rrd")
    replay = Replay(ckpt, ckpt.agent(), opts, compare, notice=lambda line: print(f"grd-viz: {line}", file=sys.stderr))
    rec = rio.recording("grd-viz-replay")
    with replay:  # the env, its renderer and the video open before anything is written
        opened = rio.open_sink(rec, sink, replay.blueprint())
        print(f"grd-viz: replaying {ckpt.path} ({ckpt.env.id}, {ckpt.method}, step {ckpt.step}); {sink.describe()}",
              file=sys.stderr)
        try:
            replay.run(rec)
        finally:
            err = opened.close()
    if err:
        raise GrdVizError(f"the recording did not reach its sink: {err}")
    if sink.kind == "save":
        print(f"{sink.path}: open it with `rerun {sink.path}`")
    rio.wait_while_serving(opened)
    return 0


def _edits(args: argparse.Namespace, ckpt):
    """--cut / --add / --set / --at as Edits (None without any), each checked against the
    checkpoint's labels and masks."""
    from grd_viz.model.causal import kept as is_kept
    from grd_viz.view.beliefs import Edits, parse_edge, parse_setting

    if not (args.cut or args.add or args.set):
        if args.at is not None:
            raise GrdVizError("--at T applies --set: give --set LABEL=VALUE too")
        return None
    if ckpt.masks is None:
        raise GrdVizError(f"{ckpt.path}: method {ckpt.method!r} learns no causal graph: --cut, --add and --set need "
                          f"a GRD checkpoint")
    o, a = ckpt.obs_labels, ckpt.act_labels
    edits = Edits([parse_edge(t, o, a, "--cut") for t in args.cut], [parse_edge(t, o, a, "--add") for t in args.add],
                  [parse_setting(t, o, a) for t in args.set], args.at)
    for flag, edges, kept in (("--cut", edits.cut, False), ("--add", edits.add, True)):
        for e in edges:
            if bool(is_kept(ckpt.masks["greedy"][e.mask])[e.index()]) == kept:
                state = "already kept" if kept else "not kept"
                print(f"grd-viz: {flag} {e.label(o, a)}: the edge is {state} by the model, so this changes nothing",
                      file=sys.stderr)
    return edits
