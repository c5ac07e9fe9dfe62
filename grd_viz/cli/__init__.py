"""The ``grd-viz`` command: one entry point, one module per subcommand (``add_parser`` and ``run``).

User mistakes (a bad path, flag or env) print one line ``grd-viz: error: ...`` and exit 2, with
no traceback. Ctrl-C during training writes a final checkpoint and exits 130.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from grd_viz.cli import dashboard, evidence, figure, graph, info, replay, report, sweep, train
from grd_viz.cli.common import Parser, termination_as_interrupt, trust_env_modules
from grd_viz.errors import GrdVizError

COMMANDS = {"train": train, "info": info, "evidence": evidence, "graph": graph, "replay": replay, "sweep": sweep,
            "figure": figure, "report": report, "dashboard": dashboard}


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="grd-viz", description="Train, inspect and replay GRD models.")
    from grd_viz import __version__
    parser.add_argument("--version", action="version", version=f"grd-viz {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for module in COMMANDS.values():
        module.add_parser(sub)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """The library's warnings as the command's one line (not Python's two, with a source line)."""
    print(f"grd-viz: warning: {message}", file=file or sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        trust_env_modules(args)
        with termination_as_interrupt(), warnings.catch_warnings():
            warnings.showwarning = _one_line_warning
            return COMMANDS[args.command].run(args)
    except GrdVizError as e:
        print(f"grd-viz: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("grd-viz: interrupted", file=sys.stderr)
        return 130
