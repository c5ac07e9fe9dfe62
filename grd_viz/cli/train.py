"""Training: ``grd-viz train``, every TrainConfig field a flag (grd_viz.config.flags)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from grd_viz.cli.common import (
    add_env_module_flag,
    fmt,
    json_object,
    jsonable,
    rerun_io,
    trust_typed_env,
)
from grd_viz.config import TrainConfig, flags
from grd_viz.errors import GrdVizError
from grd_viz.view import sinks


def add_config_flags(p: argparse.ArgumentParser) -> None:
    """One flag per TrainConfig field, from grd_viz.config's table. Defaults are SUPPRESSed, so
    that --resume can tell which flags were given."""
    for fl in flags():
        kw: dict = {"dest": fl.field, "default": argparse.SUPPRESS, "help": fl.help}
        if fl.kind == "bool":
            p.add_argument(fl.flag, action=argparse.BooleanOptionalAction, **kw)
        elif fl.kind == "json":
            p.add_argument(fl.flag, type=json_object, metavar="JSON", **kw)
        elif fl.kind == "five":
            p.add_argument(fl.flag, type=float, nargs=5, metavar=("L1", "L2", "L3", "L4", "L5"), **kw)
        elif fl.kind == "choice":  # the config says which values, in one line
            p.add_argument(fl.flag, type=str, metavar="{" + ",".join(fl.choices) + "}", **kw)
        else:
            p.add_argument(fl.flag, type=fl.type, **kw)


def add_parser(sub) -> None:
    p = sub.add_parser("train", help="train GRD (Algorithm 1) and write checkpoints",
                       description="Train GRD on a gymnasium env with delayed (episodic) reward.")
    p.add_argument("--resume", metavar="CKPT", help="continue the run of this checkpoint (its config; "
                   "flags given here override it, e.g. a larger --steps)")
    p.add_argument("--overwrite", action="store_true", help="replace the run in --out if it holds one "
                   "(its checkpoint, metrics and buffer are deleted)")
    add_env_module_flag(p)
    add_config_flags(p)
    live = p.add_argument_group("live plots in Rerun (off unless a sink is given)")
    sinks.add_sink_args(live, prefix="rerun-")
    live.add_argument("--rerun-frames-every", type=int, default=0, metavar="E",
                      help="also render an eval episode every E evaluations (every 10th frame; 0: never)")
    p.add_argument("--tensorboard", metavar="DIR", default=None,
                   help="also write TensorBoard event files, into DIR/<the run folder's name> (so runs sit side "
                        "by side: tensorboard --logdir DIR); needs pip install -e \".[tensorboard]\"")


def run(args: argparse.Namespace) -> int:
    from grd_viz.learn.trainer import Interrupted, train

    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig) if hasattr(args, f.name)}
    trust_typed_env(given.get("env"))
    ckpt = None
    if args.resume:
        from grd_viz.learn.runstate import load_checkpoint

        ckpt = load_checkpoint(args.resume)  # the one load: the trainer goes on from it
        cfg = TrainConfig.from_dict({**ckpt.config.to_dict(), "out": str(Path(args.resume).parent), **given})
    else:
        cfg = TrainConfig(**given)
    sink = sinks.sink_from_args(args, prefix="rerun-")
    if args.rerun_frames_every < 0:
        raise GrdVizError(f"--rerun-frames-every must be >= 0 (got {args.rerun_frames_every})")
    logger = board = None
    if args.tensorboard:
        from grd_viz.view.tensorboard import TensorBoardLogger

        board = TensorBoardLogger(Path(args.tensorboard) / Path(cfg.run_dir()).name)
    if sink.kind != "none":
        from grd_viz.view.live import LiveLogger

        logger = LiveLogger(sink, frames_every=args.rerun_frames_every)
    listeners = [x for x in (logger, board) if x is not None]
    ended: dict = {}

    def on_event(kind, record):
        if kind == "end":
            ended.update(record)
        for listener in listeners:
            listener(kind, record)

    try:
        path = train(cfg, resume=ckpt, on_event=on_event, overwrite=args.overwrite)
    except Interrupted as e:
        print(f"grd-viz: {e}", file=sys.stderr)
        return 130
    finally:
        for listener in listeners:
            listener.close()
    print(f"checkpoint: {path}")
    _print_outcome(ended, cfg)
    if logger is not None and logger.opened is not None:
        rerun_io().wait_while_serving(logger.opened)
    return 0


def _print_outcome(end: dict, cfg: TrainConfig) -> None:
    """The end of a run in two lines: its last evaluation and what it learned (the trainer's
    ``end`` record)."""
    if not end.get("evaluations"):
        why = "--eval-episodes 0" if cfg.eval_episodes == 0 else "it stopped before its first evaluation"
        print(f"no evaluation ({why})")
    else:
        print(f"final eval return {fmt(end['last_return'])} (best {fmt(end['best_return'])}), "
              f"corr(r~, r) {fmt(jsonable(end['corr']), 3)}")
    if end.get("parents") is not None:
        print(f"reward parents: {', '.join(end['parents']) or '-'}")
