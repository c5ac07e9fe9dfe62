"""The ``grd-viz`` command: one entry point, one subcommand per job.

User mistakes (a bad path, flag or env) print one line ``grd-viz: error: ...`` and exit 2, with
no traceback. Ctrl-C during training writes a final checkpoint and exits 130.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
import typing
from contextlib import contextmanager
from pathlib import Path

from grd_viz.config import TrainConfig, field_docs
from grd_viz.errors import GrdVizError, NoFramesError
from grd_viz.store.atomic import check_output, written
from grd_viz.view import sinks


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)  # a typo such as --step is refused, never taken for --steps
        super().__init__(*args, **kwargs)

    def error(self, message):  # one line, exit 2, like every other user error
        self.exit(2, f"grd-viz: error: {message}{_suggestion(self, message)}\n")


def _suggestion(parser: argparse.ArgumentParser, message: str) -> str:
    """'' or '; did you mean --steps?' for an unrecognized flag close to a known one."""
    import difflib

    if not message.startswith("unrecognized arguments:"):
        return ""
    def flags(p: argparse.ArgumentParser) -> list[str]:  # this parser's and its subcommands'
        out = [o for a in p._actions for o in a.option_strings if o.startswith("--")]
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                out += [o for sp in a.choices.values() for o in flags(sp)]
        return out

    known = sorted(set(flags(parser)))
    for word in message.split(":", 1)[1].split():
        if word.startswith("--"):
            close = difflib.get_close_matches(word.split("=")[0], known, n=1, cutoff=0.75)
            if close:
                return f"; did you mean {close[0]}?"
    return ""


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not valid JSON ({e.msg}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object like '{{\"key\": 1}}', got {text!r}")
    return value


def _add_config_flags(p: argparse.ArgumentParser) -> None:
    """One flag per TrainConfig field; help from the field's docstring. Defaults are SUPPRESSed so
    that --resume can tell which flags were given."""
    docs = field_docs()
    hints = typing.get_type_hints(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        flag = "--" + f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
        help_ = f"{docs.get(f.name, '')} (default: {default})"
        hint = hints[f.name]
        kw: dict = {"dest": f.name, "default": argparse.SUPPRESS, "help": help_}
        if hint is bool or f.name == "sparsity_gate":  # (sparsity_gate: unset is the task's default)
            p.add_argument(flag, action=argparse.BooleanOptionalAction, **kw)
        elif f.name == "env_kwargs":
            p.add_argument(flag, type=_json_object, metavar="JSON", **kw)
        elif f.name == "sparsity":
            p.add_argument(flag, type=float, nargs=5, metavar=("L1", "L2", "L3", "L4", "L5"), **kw)
        elif typing.get_origin(hint) is typing.Literal:  # the config says which values, in one line
            p.add_argument(flag, type=str, metavar="{" + ",".join(typing.get_args(hint)) + "}", **kw)
        else:
            p.add_argument(flag, type=hint, **kw)


def _add_env_module_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env-module", action="append", default=[], metavar="MODULE",
                   help="let a checkpoint's 'MODULE:Env-vN' env id import MODULE (which registers the env). "
                        "An id read from a file imports nothing otherwise; name only modules you trust")


def _trust_env_modules(args: argparse.Namespace) -> None:
    from grd_viz.envs.make import trust_env_module

    for name in getattr(args, "env_module", []):
        trust_env_module(name)


def _non_negative(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (got {v})")
    return v


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="grd-viz", description="Train, inspect and replay GRD models.")
    from grd_viz import __version__
    parser.add_argument("--version", action="version", version=f"grd-viz {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("train", help="train GRD (Algorithm 1) and write checkpoints",
                       description="Train GRD on a gymnasium env with delayed (episodic) reward.")
    p.add_argument("--resume", metavar="CKPT", help="continue the run of this checkpoint (its config; "
                   "flags given here override it, e.g. a larger --steps)")
    p.add_argument("--overwrite", action="store_true", help="replace the run in --out if it holds one "
                   "(its checkpoint, metrics and buffer are deleted)")
    _add_env_module_flag(p)
    _add_config_flags(p)
    live = p.add_argument_group("live plots in Rerun (off unless a sink is given)")
    sinks.add_sink_args(live, prefix="rerun-")
    live.add_argument("--rerun-frames-every", type=int, default=0, metavar="E",
                      help="also render an eval episode every E evaluations (every 10th frame; 0: never)")

    p = sub.add_parser("info", help="print what a checkpoint holds")
    p.add_argument("checkpoint", nargs="?", help="path to a checkpoint.pt (default: the shipped model)")
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = sub.add_parser("graph", help="draw or export the learned causal graph",
                       description="Write the learned causal graph of a checkpoint: an interactive page (.html), "
                                   "or the data (.graphml, .json node-link, .dot).")
    p.add_argument("checkpoint", nargs="?", help="path to a checkpoint.pt (default: the shipped model)")
    p.add_argument("-o", "--output", default="graph.html",
                   help="output file: .html (interactive), .png/.svg/.pdf (static, via kaleido + Chromium), "
                        ".graphml, .json or .dot")
    p.add_argument("-k", "--slices", type=int, default=2, help="time slices of the unrolled DAG (default 2)")
    p.add_argument("--threshold", type=float, default=None,
                   help="draw edges with P(edge) >= this (default: the greedy mask)")
    p.add_argument("--hide-unused", action="store_true", help="hide state/action dims with no drawn edge")
    p.add_argument("--masks", nargs="+", default=["s2r", "a2r", "s2s", "a2s"], metavar="MASK",
                   help="which masks to draw: s2r a2r s2s a2s (default: all)")
    p.add_argument("--full", action="store_true", help="every edge of the chosen masks (default: the reward, its "
                   "parents and the dynamics edges that lead to them, at most --max-edges)")
    p.add_argument("--max-edges", type=int, default=None, help="edges drawn in the default view, the strongest "
                   "dynamics edges first; the reward's own always stay (default 100; 40 with --summary)")
    p.add_argument("--summary", action="store_true", help="the rolled-up graph instead: one node per variable, "
                   "arcs labelled by lag (drawn as tigramite draws one)")
    p.add_argument("--return-node", action="store_true", help="add the return R with an edge from every r_t")

    p = sub.add_parser("replay", help="roll a policy out and stream rewards and frames to Rerun",
                       description="Roll the checkpoint's policy out and stream, per step, the grounded and the "
                                   "redistributed reward beside the rendered frame to Rerun (Figure A1, alive).")
    p.add_argument("checkpoint", nargs="?", help="path to a checkpoint.pt (default: the shipped model)")
    sinks.add_sink_args(p, default_save="replay.rrd")
    p.add_argument("--episodes", type=int, default=1, help="episodes to replay (default 1)")
    p.add_argument("--seed", type=_non_negative, default=0, help="seed of the first episode's reset; episode k uses seed+k")
    p.add_argument("--width", type=int, default=320, help="frame width (default 320)")
    p.add_argument("--height", type=int, default=240, help="frame height (default 240)")
    p.add_argument("--render-every", type=int, default=1, metavar="K", help="render every K-th step (default 1)")
    p.add_argument("--no-render", action="store_true", help="log no frames (rewards and states only)")
    p.add_argument("--scene3d", action="store_true", help="log the MuJoCo scene in 3D (geoms once, body poses "
                   "per step) instead of rendering images")
    p.add_argument("--max-steps", type=int, default=0, help="cut each episode after this many steps (0: the env's)")
    p.add_argument("--no-contributions", action="store_true", help="skip the gradient x input attribution")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--jpeg-quality", type=int, default=None, help="JPEG quality of the frames, 1-100 "
                   "(default 22: small files, still clear)")
    p.add_argument("--compare", nargs="+", default=[], metavar="CKPT",
                   help="also log the redistributed reward of these checkpoints (same env) on the same episodes")
    p.add_argument("--env", default=None, help="replay on this env id instead of the checkpoint's (spaces checked)")
    model = p.add_argument_group("what the learned model believes (GRD checkpoints)")
    model.add_argument("--dynamics", action="store_true",
                       help="also log the dynamics model's prediction of every state dim, in a second tab (about "
                            "1.3 MB more per 1000 HalfCheetah steps)")
    model.add_argument("--open-tab", choices=["rewards", "dynamics"], default="rewards",
                       help="the viewer's tab to show first (default rewards: the frame and Figure A1; "
                            "dynamics implies --dynamics)")
    model.add_argument("--imagine", type=_non_negative, default=25, metavar="H",
                       help="with --dynamics: imagine H steps ahead under the learned dynamics and the policy from "
                            "every H-th real state (default 25; 0: none)")
    model.add_argument("--cut", action="append", default=[], metavar="EDGE",
                       help='score the episode with this kept edge cut as well: s2r:LABEL, a2r:LABEL, s2s:SRC->TGT '
                            'or a2s:SRC->TGT, by label or index (--cut s2r:"rootx velocity"); repeatable')
    model.add_argument("--add", action="append", default=[], metavar="EDGE",
                       help="the same with an edge the model dropped put back; repeatable")
    model.add_argument("--set", action="append", default=[], metavar="LABEL=VALUE",
                       help='hold a state or action input of the model at a value (--set "rootx velocity=0"); '
                            "repeatable")
    model.add_argument("--at", type=_non_negative, default=None, metavar="T",
                       help="apply --set at step T of each episode only (default: every step)")
    _add_env_module_flag(p)

    p = sub.add_parser("sweep", help="train a grid of envs x methods x seeds x config overrides on Ray",
                       description="Train every trial of a grid (envs x methods x seeds x --grid values), each a "
                                   "normal run folder under --out, as Ray tasks: a local Ray by default, a cluster "
                                   "with --address. Run it again to resume failed or killed trials from their "
                                   "checkpoints; finished trials are skipped. Needs pip install -e \".[sweep]\".")
    p.add_argument("file", nargs="?", help="a sweep TOML file (envs, methods, seeds, out, [config], [grid], "
                                           "[method.NAME]); the flags below override it")
    p.add_argument("--envs", nargs="+", metavar="ENV", help="env ids (default: the file's, else HalfCheetah-v5)")
    p.add_argument("--methods", nargs="+", metavar="METHOD", help="methods (default: the file's, else grd)")
    p.add_argument("--seeds", nargs="+", type=_non_negative, metavar="SEED", help="seeds (default: the file's, else 0 1)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a config field for every trial (a grd-viz train flag's name: --set steps=50000); repeatable")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                   help="one more axis of the grid: a config field and its values; repeatable")
    p.add_argument("--out", default=None, help="the sweep's folder (default: the file's, else sweeps/<envs>)")
    p.add_argument("--cpus-per-trial", type=float, default=None,
                   help="CPUs Ray gives each trial (default 1: as many trials at once as cores); each trial "
                        "trains with max(1, int(this)) threads")
    p.add_argument("--address", default=None, help="join this Ray cluster (HOST:PORT or ray://HOST:10001; the "
                                                   "--out folder must be one every node sees) instead of a local Ray")
    p.add_argument("--no-progress", action="store_true", help="no progress line (state changes still print)")
    _add_env_module_flag(p)

    p = sub.add_parser("figure", help="Figure A1: redistributed vs grounded reward along one episode",
                       description="Write Figure A1 of the paper for one deterministic episode: the redistributed "
                                   "reward beside the grounded one (.html, or .json for the data).")
    p.add_argument("checkpoint", nargs="?", help="path to a checkpoint.pt (default: the shipped model)")
    p.add_argument("-o", "--output", default="figure_a1.html", help="output file: .html, .png/.svg/.pdf (via kaleido + Chromium) or .json (the data)")
    p.add_argument("--seed", type=_non_negative, default=0, help="seed of the episode's reset (default 0)")
    p.add_argument("--max-steps", type=int, default=0, help="cut the episode after this many steps (0: the env's)")
    p.add_argument("--compare", nargs="+", default=[], metavar="CKPT",
                   help="add the redistributed reward of these checkpoints (same env)")
    _add_env_module_flag(p)

    p = sub.add_parser("dashboard", help="browse the learned graphs of a folder of checkpoints (Streamlit)",
                       description="Start the Streamlit dashboard on a folder of checkpoints.")
    p.add_argument("folder", nargs="?", default=None, help="folder searched recursively for checkpoints "
                   "(default: the shipped models/)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8501, help="port (default 8501)")
    p.add_argument("--any-folder", action="store_true", help="let the sidebar open folders outside FOLDER "
                   "(by default a visitor can browse FOLDER and what lies under it, nothing else)")
    _add_env_module_flag(p)
    return parser


def cmd_dashboard(args: argparse.Namespace) -> int:
    import os
    import subprocess

    from grd_viz.store.shipped import APP_DIR, MODELS_DIR

    app = APP_DIR / "dashboard.py"
    if not app.exists():
        raise GrdVizError(f"the dashboard app is missing from this install ({app}): reinstall grd-viz")
    folder = Path(args.folder) if args.folder else MODELS_DIR
    if not folder.is_dir():
        raise GrdVizError(f"{folder}: no such folder (pass the folder that holds your checkpoints)")
    if not 0 < args.port < 65536:
        raise GrdVizError(f"--port must be in 1..65535 (got {args.port})")
    _check_port_free(args.host, args.port)
    env = {**os.environ, "GRD_VIZ_FOLDER": str(folder.resolve()), "GRD_VIZ_ENV_MODULES": ",".join(args.env_module),
           "GRD_VIZ_ANY_FOLDER": "1" if args.any_folder else ""}
    # -P: the working folder is not put on the import path (a run folder's .py files never shadow a module)
    cmd = [sys.executable, "-P", "-m", "streamlit", "run", str(app), "--server.address", args.host,
           "--server.port", str(args.port), "--server.headless", "true", "--browser.gatherUsageStats", "false", "--client.toolbarMode", "minimal"]
    print(f"grd-viz: dashboard on http://{args.host}:{args.port} for {folder} (Ctrl-C to stop)", file=sys.stderr)
    sys.stderr.flush()
    if os.name == "posix":  # become the server: a signal to this process reaches Streamlit itself
        os.execve(sys.executable, cmd, env)
    try:
        return subprocess.call(cmd, env=env)
    except KeyboardInterrupt:
        return 0


def _check_port_free(host: str, port: int) -> None:
    """Refuse, before anything claims to serve, a port that is in use or that this user may not bind."""
    import errno
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise GrdVizError(f"--host {host}: not an address of this machine ({e.strerror})") from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
        except OSError as e:
            why = {errno.EADDRINUSE: "is in use", errno.EACCES: "may not be bound by this user (ports below 1024 "
                   "need root)", errno.EADDRNOTAVAIL: "is not on an address of this machine"}.get(e.errno, e.strerror)
            raise GrdVizError(f"--port {port} on {host} {why}: pick another with --port") from None


def _checkpoint_arg(path):
    from grd_viz.learn.runstate import load_checkpoint

    if path is None:
        from grd_viz.store.shipped import default_checkpoint

        path = default_checkpoint()
    return load_checkpoint(path)


@contextmanager
def _termination_as_interrupt():
    """SIGTERM and SIGHUP (a closed terminal) end the command as Ctrl-C does: through its cleanup
    (a Rerun server it started is stopped), not by the default action, which skips it."""
    def handler(signum, frame):
        raise KeyboardInterrupt
    old = {}
    for sig in (signal.SIGTERM, signal.SIGHUP):
        try:
            old[sig] = signal.signal(sig, handler)
        except (ValueError, OSError):  # not the main thread, or no such signal here
            pass
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def _trust_typed_env(env_id: str | None) -> None:
    """An env id typed on the command line is the user's own choice: its module may be imported."""
    from grd_viz.envs.make import env_module, trust_env_module

    if env_id and env_module(env_id):
        trust_env_module(env_module(env_id))


def cmd_replay(args: argparse.Namespace) -> int:
    _trust_typed_env(args.env)
    rio = _rerun_io()
    from grd_viz.view.replay import ReplayOptions, blueprint, open_replay_env, replay

    opts = ReplayOptions(episodes=args.episodes, seed=args.seed, width=args.width, height=args.height,
                         progress=not args.no_progress,
                         render_every=args.render_every, render=not args.no_render, scene3d=args.scene3d,
                         max_steps=args.max_steps, contributions=not args.no_contributions,
                         env_id=args.env, dynamics=args.dynamics or args.open_tab == "dynamics",
                         imagine=args.imagine,
                         active_tab=1 if args.open_tab == "dynamics" else None,
                         **({} if args.jpeg_quality is None else {"jpeg_quality": args.jpeg_quality}))
    opts.check()
    ckpt = _checkpoint_arg(args.checkpoint)
    opts.edits = _edits(args, ckpt)
    compare = [_checkpoint_arg(c) for c in args.compare]
    from grd_viz.view.rollout import check_comparable

    check_comparable(ckpt, compare)
    sink = sinks.sink_from_args(args, default_save="replay.rrd")
    try:  # every env / renderer problem before anything is written
        env = open_replay_env(ckpt, opts)
    except NoFramesError:
        if args.render_every != 1 or args.width != 320 or args.height != 240:
            raise  # frames were asked for explicitly
        print(f"grd-viz: {ckpt.env.id if args.env is None else args.env} renders no frames; replaying rewards "
              f"and states only", file=sys.stderr)
        opts.render = False
        env = open_replay_env(ckpt, opts)
    import rerun as rr

    rec = rr.RecordingStream("grd-viz-replay")
    try:
        opened = rio.open_sink(rec, sink, blueprint(ckpt, opts))
    except GrdVizError:
        env.close()
        raise
    print(f"grd-viz: replaying {ckpt.path} ({ckpt.env.id}, {ckpt.method}, step {ckpt.step}); {sink.describe()}",
          file=sys.stderr)
    try:
        replay(ckpt, rec, opts, compare, env=env)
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
    from grd_viz.view.beliefs import Edits, parse_edge, parse_setting

    if not (args.cut or args.add or args.set):
        if args.at is not None:
            raise GrdVizError("--at T applies --set: give --set LABEL=VALUE too")
        return None
    if ckpt.masks is None:
        raise GrdVizError(f"{ckpt.path}: method {ckpt.method!r} learns no causal graph: --cut, --add and --set need "
                          f"a GRD checkpoint")
    o, a = ckpt.obs_labels, ckpt.act_labels
    greedy = ckpt.masks["greedy"]
    edits = Edits([parse_edge(t, o, a, "--cut") for t in args.cut], [parse_edge(t, o, a, "--add") for t in args.add],
                  [parse_setting(t, o, a) for t in args.set], args.at)
    for flag, edges, kept in (("--cut", edits.cut, False), ("--add", edits.add, True)):
        for e in edges:
            if bool(greedy[e.mask][e.index()] > 0.5) == kept:
                state = "already kept" if kept else "not kept"
                print(f"grd-viz: {flag} {e.label(o, a)}: the edge is {state} by the model, so this changes nothing",
                      file=sys.stderr)
    return edits


def cmd_sweep(args: argparse.Namespace) -> int:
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


def cmd_figure(args: argparse.Namespace) -> int:
    from grd_viz.view.rollout import check_comparable, episode, rewards_of

    out = Path(args.output)
    ext = out.suffix.lower()
    if ext not in (".html", ".png", ".svg", ".pdf", ".json"):
        raise GrdVizError(f"{out}: unknown output type {ext or '(none)'!r}; use .html, .png, .svg, .pdf or .json")
    check_output(out)
    if args.max_steps < 0:
        raise GrdVizError(f"--max-steps must be >= 0 (got {args.max_steps})")
    ckpt = _checkpoint_arg(args.checkpoint)
    compare = [_checkpoint_arg(c) for c in args.compare]
    check_comparable(ckpt, compare)
    from grd_viz.view.figures import compared_stats

    data = episode(ckpt, args.seed, args.max_steps)
    others = {name: r.tolist() for name, r in rewards_of(compare, data).items()}
    stats = compared_stats(data, others)
    if ext == ".json":
        text = json.dumps({"checkpoint": str(ckpt.path), "env": ckpt.env.id, "method": ckpt.method,
                           "step": ckpt.step, **data.to_dict(), "compare": others,
                           "compare_summary": {k: {m: _num(v) for m, v in st.items()} for k, st in stats.items()}})
        written(out, lambda p: p.write_text(text))
    else:
        from grd_viz.view.figures import figure_a1, write_static

        fig = figure_a1(data, title=f"{ckpt.env.id} · {ckpt.method} · step {ckpt.step}", others=others,
                        interactive=ext == ".html")  # a static image shows every step, no slider
        if ext == ".html":
            written(out, lambda p: fig.write_html(p, include_plotlyjs=True, full_html=True))
        else:
            write_static(fig, out, width=1000, height=450)
    print(data.summary.line())
    for name, st in stats.items():
        print(f"  {name} on the same episode: sum r~ {st['sum']:.3f}, corr(r~, r) {_fmt(_num(st['corr']), 3)}, "
              f"mse {_fmt(_num(st['mse']), 4)}")
    print(f"{out}: written")
    return 0


def _rerun_io():
    """Rerun itself (slow to import), only when a command logs."""
    from grd_viz.view import rerun_io

    return rerun_io


def cmd_train(args: argparse.Namespace) -> int:
    from grd_viz.learn.trainer import Interrupted, train

    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig) if hasattr(args, f.name)}
    _trust_typed_env(given.get("env"))
    if args.resume:
        from grd_viz.learn.runstate import load_checkpoint

        ckpt = load_checkpoint(args.resume)
        base = ckpt.config.to_dict()
        base.setdefault("out", "")
        base["out"] = str(Path(args.resume).parent)
        cfg = TrainConfig.from_dict({**base, **given})
    else:
        cfg = TrainConfig(**given)
    sink = sinks.sink_from_args(args, prefix="rerun-")
    if args.rerun_frames_every < 0:
        raise GrdVizError(f"--rerun-frames-every must be >= 0 (got {args.rerun_frames_every})")
    logger = None
    if sink.kind != "none":
        from grd_viz.view.live import LiveLogger

        logger = LiveLogger(sink, frames_every=args.rerun_frames_every)
    try:
        path = train(cfg, resume=args.resume, on_event=logger, overwrite=args.overwrite)
    except Interrupted as e:
        print(f"grd-viz: {e}", file=sys.stderr)
        return 130
    finally:
        if logger is not None:
            logger.close()
    print(f"checkpoint: {path}")
    _print_outcome(path)
    if logger is not None and logger.opened is not None:
        _rerun_io().wait_while_serving(logger.opened)
    return 0


def _print_outcome(path) -> None:
    """The end of a run in two lines: its last evaluation and what it learned."""
    from grd_viz.learn.runstate import load_checkpoint

    ckpt = load_checkpoint(path)
    if not len(ckpt.history):
        why = "--eval-episodes 0" if ckpt.config.eval_episodes == 0 else "it stopped before its first evaluation"
        print(f"no evaluation ({why})")
    else:
        corr = ckpt.history.reward_corr[-1].item()
        print(f"final eval return {_fmt(ckpt.last_return)} (best {_fmt(ckpt.best_return)}), "
              f"corr(r~, r) {_fmt(_num(corr), 3)}")
    if ckpt.masks is not None:
        s_par, a_par = ckpt.reward_parents()
        print(f"reward parents: {', '.join(s_par + a_par) or '-'}")


def _fmt(x, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _num(x: float) -> float | None:
    """JSON has no NaN: an undefined figure (e.g. a correlation of a constant) is null."""
    return None if x != x else float(x)


def cmd_info(args: argparse.Namespace) -> int:
    ckpt = _checkpoint_arg(args.checkpoint)
    h = ckpt.history
    masks = ckpt.masks
    if masks is None:
        parents = compact = None  # a method without masks has no reward parents to list
    else:
        probs = {k: masks["probs"][k].tolist() for k in ("s2r", "a2r")}
        s_idx, a_idx = ckpt.reward_parent_indices()
        parents = {"state": [{"label": ckpt.obs_labels[i], "p_edge": round(probs["s2r"][i], 4)} for i in s_idx],
                   "action": [{"label": ckpt.act_labels[i], "p_edge": round(probs["a2r"][i], 4)} for i in a_idx]}
        compact = ckpt.policy_state()
    updates = ckpt.counters.updates
    info = {
        "checkpoint": str(ckpt.path), "env": ckpt.env.id, "env_kwargs": ckpt.env.kwargs, "method": ckpt.method,
        "step": ckpt.step, "episodes": ckpt.counters.episodes, "updates": updates, "seed": ckpt.config.seed,
        "obs_dim": ckpt.env.obs_dim, "act_dim": ckpt.env.act_dim,
        "last_eval_return": ckpt.last_return, "best_eval_return": ckpt.best_return,
        "evaluations": [{"step": int(s), "return": float(r), "reward_corr": _num(c)}
                        for s, r, c in zip(h.step.tolist(), h.eval_return.tolist(), h.reward_corr.tolist())],
        "reward_parents": parents, "compact_policy_state": compact,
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
    print(f"eval return last {_fmt(info['last_eval_return'])}   best {_fmt(info['best_eval_return'])}")
    evals = info["evaluations"]
    if evals:
        shown = evals[-10:]
        print(f"evaluations ({'all ' + str(len(evals)) if len(shown) == len(evals) else f'last 10 of {len(evals)}'}):")
        for e in shown:
            print(f"  step {e['step']:>9}  return {e['return']:>10.2f}  corr(r~, r) {_fmt(e['reward_corr'], 3)}")
    if parents is None:
        print("masks       none (this method learns no causal structure)")
    else:
        for kind, dim in (("state", ckpt.env.obs_dim), ("action", ckpt.env.act_dim)):
            items = ", ".join(f"{p['label']} ({p['p_edge']:.2f})" for p in parents[kind]) or "-"
            print(f"reward parents ({kind}, {len(parents[kind])}/{dim}, P(edge)): {items}")
        print(f"policy state c^(s->pi) ({len(compact or [])}/{ckpt.env.obs_dim}): {', '.join(compact or []) or '-'}")
    return 0


GRAPH_FORMATS = (".html", ".png", ".svg", ".pdf", ".graphml", ".json", ".dot")


def cmd_graph(args: argparse.Namespace) -> int:
    from grd_viz.model.causal import MASK_NAMES
    from grd_viz.view.graph import (
        MAX_DRAWN_EDGES,
        MAX_SUMMARY_EDGES,
        MaskSet,
        reward_graph,
        reward_summary,
        summary_graph,
        to_dot,
        to_json,
        unrolled_graph,
        write_graphml,
    )

    out = Path(args.output)
    ext = out.suffix.lower()
    if ext not in GRAPH_FORMATS:
        raise GrdVizError(f"{out}: unknown output type {ext or '(none)'!r}; use one of {', '.join(GRAPH_FORMATS)}")
    if args.max_edges is not None and args.max_edges < 1:
        raise GrdVizError(f"--max-edges must be >= 1 (got {args.max_edges})")
    check_output(out)
    ckpt = _checkpoint_arg(args.checkpoint)
    ms = MaskSet.from_checkpoint(ckpt)
    if args.summary and not args.full and set(args.masks) == set(MASK_NAMES):
        g = reward_summary(ms, args.threshold, args.max_edges or MAX_SUMMARY_EDGES)
    elif args.summary:
        g = summary_graph(ms, args.threshold, args.hide_unused, args.masks)
    elif args.full or set(args.masks) != set(MASK_NAMES):  # a choice of masks is a choice of edges: all drawn
        g = unrolled_graph(ms, args.slices, args.threshold, args.hide_unused, args.return_node, args.masks)
    else:
        g = reward_graph(ms, args.slices, args.threshold, args.return_node, args.max_edges or MAX_DRAWN_EDGES)
    if ext in (".html", ".png", ".svg", ".pdf"):
        from grd_viz.view.figures import dag_figure, summary_figure, write_static

        title = f"{ckpt.env.id} · {ckpt.method} · step {ckpt.step}"
        fig = summary_figure(g, title=title) if args.summary else dag_figure(g, title=title)
        if ext == ".html":
            written(out, lambda p: fig.write_html(p, include_plotlyjs=True, full_html=True))
        else:
            write_static(fig, out)
    elif ext == ".graphml":
        written(out, lambda p: write_graphml(g, p))
    elif ext == ".json":
        written(out, lambda p: p.write_text(to_json(g)))
    else:
        written(out, lambda p: p.write_text(to_dot(g)))
    view = ""
    if g.graph.get("view") == "reward":
        view = " (the reward and its ancestors" + (f"; {g.graph['dropped']} weaker dynamics edges left out" if
                                                    g.graph["dropped"] else "") + "; --full for every edge)"
    print(f"{out}: {g.number_of_nodes()} nodes, {g.number_of_edges()} edges{view}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        _trust_env_modules(args)
        with _termination_as_interrupt():
            return {"train": cmd_train, "info": cmd_info, "graph": cmd_graph, "replay": cmd_replay, "sweep": cmd_sweep,
                    "figure": cmd_figure, "dashboard": cmd_dashboard}[args.command](args)
    except GrdVizError as e:
        print(f"grd-viz: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("grd-viz: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
