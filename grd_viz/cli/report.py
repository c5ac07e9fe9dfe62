"""``grd-viz report``: a run as one self-contained HTML file."""

from __future__ import annotations

import argparse
from pathlib import Path

from grd_viz.cli.common import add_env_module_flag, checkpoint_arg, non_negative
from grd_viz.errors import GrdVizError
from grd_viz.store.atomic import check_output, written


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="write a run as one self-contained HTML file to share",
                       description="Write one HTML file, offline (plotly.js inlined once), with the learned graph "
                                   "and its summary, Figure A1 of one whole episode, the masks, the training curves, "
                                   "the reward edges with their evidence, and the config.")
    p.add_argument("checkpoint", nargs="?", help="path to a checkpoint.pt (default: the shipped model)")
    p.add_argument("-o", "--output", default="report.html", help="output file (.html; default report.html)")
    p.add_argument("--seed", type=non_negative, default=0, help="seed of Figure A1's episode (default 0)")
    p.add_argument("--max-steps", type=non_negative, default=0, help="cut the episode (0: the env's limit)")
    add_env_module_flag(p)


def run(args: argparse.Namespace) -> int:
    out = Path(args.output)
    if out.suffix.lower() != ".html":
        raise GrdVizError(f"{out}: a report is written as .html")
    check_output(out)
    ckpt = checkpoint_arg(args.checkpoint)
    from grd_viz.view.report import build_report

    text = build_report(ckpt, args.seed, args.max_steps)
    written(out, lambda p: p.write_text(text))
    print(f"{out}: written ({len(text) / 2**20:.1f} MB, offline)")
    return 0
