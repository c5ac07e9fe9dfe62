"""What every command shares: the parser that errs in one line, flag types, the checkpoint
argument (default: the shipped model), env modules the user trusts, and signals as Ctrl-C."""

from __future__ import annotations

import argparse
import json
import signal
from pathlib import Path

from grd_viz.errors import GrdVizError
from grd_viz.process import interrupt_on


class Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)  # a typo such as --step is refused, never taken for --steps
        super().__init__(*args, **kwargs)

    def error(self, message):  # one line, exit 2, like every other user error
        self.exit(2, f"grd-viz: error: {message}{suggestion(self, message)}\n")


def suggestion(parser: argparse.ArgumentParser, message: str) -> str:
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


def json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not valid JSON ({e.msg}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"must be a JSON object like '{{\"key\": 1}}', got {text!r}")
    return value


def add_env_module_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--env-module", action="append", default=[], metavar="MODULE",
                   help="let a checkpoint's 'MODULE:Env-vN' env id import MODULE (which registers the env). "
                        "An id read from a file imports nothing otherwise; name only modules you trust")


def trust_env_modules(args: argparse.Namespace) -> None:
    from grd_viz.envs.make import trust_env_module

    for name in getattr(args, "env_module", []):
        trust_env_module(name)


def non_negative(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (got {v})")
    return v


def checkpoint_arg(path):
    """The checkpoint a command is given: a checkpoint file, a run folder (its checkpoint.pt), or
    None for the shipped model."""
    from grd_viz.learn.runstate import load_checkpoint
    from grd_viz.store.runfolder import CHECKPOINT

    if path is None:
        from grd_viz.store.shipped import default_checkpoint

        path = default_checkpoint()
    elif Path(path).is_dir():
        if not (Path(path) / CHECKPOINT).is_file():
            raise GrdVizError(f"{path}: a folder without a {CHECKPOINT}: give a run folder or a checkpoint file")
        path = Path(path) / CHECKPOINT
    return load_checkpoint(path)


def termination_as_interrupt():
    """SIGTERM and SIGHUP (a closed terminal) end the command as Ctrl-C does: through its cleanup
    (a Rerun server it started is stopped), not by the default action, which skips it. Ctrl-C
    itself is remembered the same way, so that none is lost where Python swallows it."""
    return interrupt_on((signal.SIGINT, signal.SIGTERM, signal.SIGHUP))


def trust_typed_env(env_id: str | None) -> None:
    """An env id typed on the command line is the user's own choice: its module may be imported."""
    from grd_viz.envs.make import env_module, trust_env_module

    if env_id and env_module(env_id):
        trust_env_module(env_module(env_id))


def fmt(x, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def jsonable(d):
    """Plain data for JSON, which has no NaN: an undefined figure (a correlation of a constant, an
    effect not measured) is null."""
    if isinstance(d, dict):
        return {k: jsonable(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [jsonable(v) for v in d]
    if isinstance(d, float):
        return None if d != d else d
    return d


def edge_line(e) -> str:
    """A reward edge's evidence on one line (state, effect, interval, p, group), as ``info`` and
    ``evidence`` print it."""
    x = e.evidence
    group = f"  group {x.group} ({x.group_state})" if x.group else ""
    return f"{x.state:<21} {x.effect:>9.2e}  [{x.low:>9.2e}, {x.high:>9.2e}]  p {x.p:<8.2g}{group}".rstrip()


def rerun_io():
    """Rerun itself (slow to import), only when a command logs."""
    from grd_viz.view import rerun_io

    return rerun_io
