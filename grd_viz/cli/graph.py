"""``grd-viz graph``: the learned causal graph, drawn or exported."""

from __future__ import annotations

import argparse
from pathlib import Path

from grd_viz.cli.common import checkpoint_arg
from grd_viz.errors import GrdVizError
from grd_viz.store.atomic import check_output, written


def add_parser(sub) -> None:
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


GRAPH_FORMATS = (".html", ".png", ".svg", ".pdf", ".graphml", ".json", ".dot")


def run(args: argparse.Namespace) -> int:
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
    ckpt = checkpoint_arg(args.checkpoint)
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
        from grd_viz.view.figures.dag import dag_figure
        from grd_viz.view.figures.static import write_static
        from grd_viz.view.figures.summary import summary_figure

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
