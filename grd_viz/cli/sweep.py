"""``grd-viz sweep``: a grid of runs on Ray."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from grd_viz.cli.common import add_env_module_flag, non_negative


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="train a grid of envs x methods x seeds x config overrides on Ray",
                       description="Train every trial of a grid (envs x methods x seeds x --grid values), each a "
                                   "normal run folder under --out, as Ray tasks: a local Ray by default, a cluster "
                                   "with --address. Run it again to resume failed or killed trials from their "
                                   "checkpoints; finished trials are skipped. Needs pip install -e \".[sweep]\".")
    p.add_argument("file", nargs="?", help="a sweep TOML file (envs, methods, seeds, out, [config], [grid], "
                                           "[method.NAME]); the flags below override it")
    p.add_argument("--envs", nargs="+", metavar="ENV", help="env ids (default: the file's, else HalfCheetah-v5)")
    p.add_argument("--methods", nargs="+", metavar="METHOD", help="methods (default: the file's, else grd)")
    p.add_argument("--seeds", nargs="+", type=non_negative, metavar="SEED",
                   help="seeds (default: the file's, else 0 1)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a config field for every trial (a grd-viz train flag's name: --set steps=50000); repeatable")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                   help="one more axis of the grid: a config field and its values; repeatable")
    p.add_argument("--out", default=None, help="the sweep's folder (default: the file's, else sweeps/<envs>)")
    p.add_argument("--cpus-per-trial", type=float, default=None,
                   help="CPUs Ray gives each trial (default 1: as many trials at once as cores); each trial "
                        "trains with max(1, int(this)) threads")
    p.add_argument("--gpus-per-trial", type=float, default=None,
                   help="the share of a GPU Ray gives each trial (default 0: every trial trains on the CPU, its "
                        "GPUs hidden; 0.25: four trials share each GPU, each with --device auto)")
    p.add_argument("--address", default=None, help="join this Ray cluster (HOST:PORT or ray://HOST:10001; the "
                                                   "--out folder must be one every node sees) instead of a local Ray")
    p.add_argument("--no-progress", action="store_true", help="no progress line (state changes still print)")
    add_env_module_flag(p)


def run(args: argparse.Namespace) -> int:
    from grd_viz.sweep.spec import SweepSpec, load_file, parse_assignment, parse_axis

    base = load_file(args.file) if args.file else {}
    envs = args.envs or base.get("envs") or ["HalfCheetah-v5"]
    config = dict(base.get("config", {}))
    config.update(parse_assignment(t) for t in args.set)
    grid = dict(base.get("grid", {}))
    grid.update(parse_axis(t) for t in args.grid)
    out = Path(args.out) if args.out else base.get("out") or Path("sweeps") / "+".join(
        e.split(":")[-1].replace("/", "_") for e in envs)
    spec = SweepSpec(envs=envs, methods=args.methods or base.get("methods") or ["grd"],
                     seeds=args.seeds or base.get("seeds") or [0, 1], out=Path(out).resolve(), config=config,
                     grid=grid, per_method=base.get("per_method", {}),
                     cpus_per_trial=args.cpus_per_trial if args.cpus_per_trial is not None
                     else base.get("cpus_per_trial", 1.0),
                     gpus_per_trial=args.gpus_per_trial if args.gpus_per_trial is not None
                     else base.get("gpus_per_trial", 0.0),
                     env_modules=[*base.get("env_modules", []), *args.env_module])
    from grd_viz.sweep.engine import run_sweep

    try:
        states = run_sweep(spec, args.address, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"grd-viz: sweep stopped; run the same command again to resume it ({spec.out})", file=sys.stderr)
        return 130
    failed = [s for s in states if s.status == "failed"]
    done = sum(s.status in ("done", "skipped") for s in states)
    print(f"{spec.out}: {done} of {len(states)} trials finished; open it with `grd-viz dashboard {spec.out}`")
    if failed:
        print(f"grd-viz: {len(failed)} trial(s) failed ({', '.join(s.trial.name for s in failed[:4])}"
              f"{', ...' if len(failed) > 4 else ''}; each has a train.log): run the sweep again to resume them",
              file=sys.stderr)
        return 1
    return 0
