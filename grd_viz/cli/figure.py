"""``grd-viz figure``: Figure A1 for one episode."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from grd_viz.cli.common import (
    add_env_module_flag,
    checkpoint_arg,
    fmt,
    jsonable,
    non_negative,
)
from grd_viz.errors import GrdVizError
from grd_viz.store.atomic import check_output, written


def add_parser(sub) -> None:
    p = sub.add_parser("figure", help="Figure A1: redistributed vs grounded reward along one episode",
                       description="Write Figure A1 of the paper for one deterministic episode: the redistributed "
                                   "reward beside the grounded one (.html, or .json for the data).")
    p.add_argument("checkpoint", nargs="?", help="path to a checkpoint.pt (default: the shipped model)")
    p.add_argument("-o", "--output", default="figure_a1.html",
                   help="output file: .html, .png/.svg/.pdf (via kaleido + Chromium) or .json (the data)")
    p.add_argument("--seed", type=non_negative, default=0, help="seed of the episode's reset (default 0)")
    p.add_argument("--max-steps", type=int, default=0, help="cut the episode after this many steps (0: the env's)")
    p.add_argument("--compare", nargs="+", default=[], metavar="CKPT",
                   help="add the redistributed reward of these checkpoints (same env)")
    add_env_module_flag(p)


def run(args: argparse.Namespace) -> int:
    from grd_viz.view.rollout import check_comparable, episode, rewards_of

    out = Path(args.output)
    ext = out.suffix.lower()
    if ext not in (".html", ".png", ".svg", ".pdf", ".json"):
        raise GrdVizError(f"{out}: unknown output type {ext or '(none)'!r}; use .html, .png, .svg, .pdf or .json")
    check_output(out)
    if args.max_steps < 0:
        raise GrdVizError(f"--max-steps must be >= 0 (got {args.max_steps})")
    ckpt = checkpoint_arg(args.checkpoint)
    compare = [checkpoint_arg(c) for c in args.compare]
    check_comparable(ckpt, compare)
    from grd_viz.view.figures.rewards import compared_stats

    data = episode(ckpt, args.seed, args.max_steps)
    others = {name: r.tolist() for name, r in rewards_of(compare, data).items()}
    stats = compared_stats(data, others)
    if ext == ".json":
        text = json.dumps({"checkpoint": str(ckpt.path), "env": ckpt.env.id, "method": ckpt.method,
                           "step": ckpt.step, **data.to_dict(), "compare": others,
                           "compare_summary": {k: {m: jsonable(v) for m, v in st.items()} for k, st in stats.items()}})
        written(out, lambda p: p.write_text(text))
    else:
        from grd_viz.view.figures.rewards import figure_a1
        from grd_viz.view.figures.static import write_static

        fig = figure_a1(data, title=f"{ckpt.env.id} · {ckpt.method} · step {ckpt.step}", others=others,
                        interactive=ext == ".html")  # a static image shows every step, no slider
        if ext == ".html":
            written(out, lambda p: fig.write_html(p, include_plotlyjs=True, full_html=True))
        else:
            write_static(fig, out, width=1000, height=450)
    print(data.summary.line())
    for name, st in stats.items():
        print(f"  {name} on the same episode: sum r~ {st['sum']:.3f}, corr(r~, r) {fmt(jsonable(st['corr']), 3)}, "
              f"mse {fmt(jsonable(st['mse']), 4)}")
    print(f"{out}: written")
    return 0
