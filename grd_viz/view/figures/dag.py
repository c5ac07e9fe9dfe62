"""The time-unrolled DAG of a learned graph (:func:`grd_viz.view.graph.unrolled_graph` and
:func:`~grd_viz.view.graph.reward_graph`): states and actions in rows, time slices in columns, the
reward's edges red and drawn by their evidence, the dynamics grey and drawn by P(edge)."""

from __future__ import annotations

import networkx as nx
import plotly.graph_objects as go

from grd_viz.learn.edges import group_words
from grd_viz.view.graph import REWARD_X_OFFSET, node_positions
from grd_viz.view.style import (
    COMPACT_COLOR,
    EVIDENCE_STYLE,
    EVIDENCE_WORDS,
    KIND_STYLE,
    LAGGED_COLOR,
    REWARD_PARENT_COLOR,
    WITHIN_COLOR,
    edge_look,
    edge_opacity,
    edge_width,
)

#: Up to this many edges each is an arrow of its own (hover, its evidence); beyond, line traces.
MAX_ANNOTATED_EDGES = 1500


def edge_evidence_text(d: dict) -> str:
    """A reward edge's evidence in the hover text of a graph ('' without evidence)."""
    if "evidence" not in d:
        return ""
    group = f"<br>tested in group {d['group']}: {d['group_evidence']}" if d.get("group") else ""
    return (f"<br>evidence: {EVIDENCE_WORDS[d['evidence']]}<br>effect {d['effect']:.2e} of the returns' variance "
            f"[{d['effect_low']:.2e}, {d['effect_high']:.2e}] (95%), p {d['p']:.2g}{group}")


def _edge_hover(g, u, v, d) -> str:
    text = (f"{g.nodes[u]['label']} (t={g.nodes[u]['slice']}) → {g.nodes[v]['label']} (t={g.nodes[v]['slice']})"
            f"<br>mask {d['mask']}  P(edge) = {d['prob']:.3f} (a training quantity)  greedy mask: "
            f"{'kept' if d['kept'] else 'dropped'}")
    return text + edge_evidence_text(d)


def dag_figure(g: nx.DiGraph, title: str = "") -> go.Figure:
    """The time-unrolled DAG. One arrow annotation per drawn edge (named ``u->v``) while there are
    at most MAX_ANNOTATED_EDGES; beyond that, edges are line traces bucketed by probability."""
    pos = node_positions(g)
    fig = go.Figure()
    edges = list(g.edges(data=True))
    annotations = _edge_arrows(g, pos, edges) if len(edges) <= MAX_ANNOTATED_EDGES else []
    if len(edges) > MAX_ANNOTATED_EDGES:
        _edge_lines(fig, pos, edges)
    _node_traces(fig, g, pos)
    _legend_edges(fig, g)
    _layout(fig, g, pos, title, annotations)
    return fig


def _edge_arrows(g: nx.DiGraph, pos: dict, edges: list) -> list[dict]:
    """One arrow annotation per edge, as plain dicts set at once (add_annotation one by one is
    quadratic); the dynamics lighter than the edges into the reward, which the view is about."""
    out = []
    for u, v, d in edges:
        (x0, y0), (x1, y1) = pos[u], pos[v]
        width, alpha = edge_look(d)
        alpha *= 0.35 if d["lag"] else 1.0
        color = (LAGGED_COLOR if d["lag"] else WITHIN_COLOR).format(a=round(alpha, 3))
        out.append(dict(x=x1, y=y1, ax=x0, ay=y0, xref="x", yref="y", axref="x", ayref="y", showarrow=True,
                        arrowhead=2, arrowsize=0.7, arrowwidth=width, arrowcolor=color, standoff=7, startstandoff=7,
                        text="", name=f"{u}->{v}", hovertext=_edge_hover(g, u, v, d)))
    return out


def _edge_lines(fig: go.Figure, pos: dict, edges: list) -> None:
    """A large graph's edges as a few line traces, bucketed by P(edge) and lag: no per-edge objects."""
    for lo, hi in ((0.0, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 1.01)):
        for lag in (1, 0):
            xs, ys = [], []
            for u, v, d in edges:
                if lo <= d["prob"] < hi and d["lag"] == lag:
                    xs += [pos[u][0], pos[v][0], None]
                    ys += [pos[u][1], pos[v][1], None]
            if xs:
                mid = (lo + min(hi, 1.0)) / 2
                color = (LAGGED_COLOR if lag else WITHIN_COLOR).format(a=round(edge_opacity(mid), 3))
                fig.add_trace(go.Scatter(x=xs, y=ys, mode="lines", hoverinfo="skip", showlegend=False,
                                         line=dict(width=edge_width(mid), color=color),
                                         name=f"edges P in [{lo:.2f}, {min(hi, 1):.2f})"))


def _node_traces(fig: go.Figure, g: nx.DiGraph, pos: dict) -> None:
    """A trace per kind of node, outlined as a reward parent or a dim of c^{s->pi}; labels left of
    the first column and right of the last one's reward fan; the outlines' legend."""
    last = g.graph.get("slices", 1) - 1
    for kind, style in KIND_STYLE.items():
        nodes = [(n, d) for n, d in g.nodes(data=True) if d["kind"] == kind]
        if not nodes:
            continue
        line_w = [3 if d.get("compact") else 1 for _, d in nodes]
        line_c = [REWARD_PARENT_COLOR if d.get("reward_parent") else (COMPACT_COLOR if d.get("compact") else "#FFFFFF")
                  for _, d in nodes]
        hover = [f"{d['label']}<br>{kind} {d['index']}, t={d['slice']}"
                 + ("<br>reward parent" if d.get("reward_parent") else "")
                 + ("<br>in the policy state c^(s→π)" if d.get("compact") else "") for _, d in nodes]
        text = [d["label"] if (d["slice"] == 0 or kind in ("reward", "return")) else "" for _, d in nodes]
        fig.add_trace(go.Scatter(
            x=[pos[n][0] for n, _ in nodes], y=[pos[n][1] for n, _ in nodes], mode="markers+text", name=kind,
            text=text, textposition="middle left" if kind in ("state", "action") else "bottom center",
            textfont=dict(size=12), cliponaxis=False, hovertext=hover, hoverinfo="text",
            customdata=[n for n, _ in nodes],
            marker=dict(size=14, symbol=style["symbol"], color=style["color"], line=dict(width=line_w, color=line_c))))
        if last > 0 and kind in ("state", "action"):  # the last column's labels, right of its reward's fan
            ends = [(n, d) for n, d in nodes if d["slice"] == last]
            fig.add_trace(go.Scatter(x=[last + REWARD_X_OFFSET + 0.04] * len(ends), y=[pos[n][1] for n, _ in ends],
                                     mode="text", text=[d["label"] for _, d in ends], textposition="middle right",
                                     textfont=dict(size=12, color="#555"), cliponaxis=False, hoverinfo="skip",
                                     showlegend=False))
    for name, color in (("reward parent (orange outline)", REWARD_PARENT_COLOR),
                        ("in the policy state c^(s→π) (black outline)", COMPACT_COLOR)):
        fig.add_trace(go.Scatter(x=[None], y=[None], mode="markers", name=name, legendgroup="nodes",
                                 marker=dict(size=12, color=KIND_STYLE["state"]["color"],
                                             line=dict(width=3, color=color))))


def _layout(fig: go.Figure, g: nx.DiGraph, pos: dict, title: str, annotations: list[dict]) -> None:
    """The title with what is drawn, a column per slice, room for the labels (about 7 px a character)."""
    slices = g.graph.get("slices", 1)
    n_rows = max(1, len({p[1] for p in pos.values()}))
    drawn = "the greedy mask" if g.graph.get("threshold", -1.0) < 0 else f"P(edge) >= {g.graph['threshold']:g}"
    note = f"edges drawn: {drawn}; red into the reward r, grey the dynamics"
    if g.graph.get("evidence") == "not calibrated":
        note += "<br><b>the evidence is NOT CALIBRATED on this run</b>: its placebos pass too often"
    note += _groups_note(g)
    if g.graph.get("view") == "reward":
        note += "<br>the dynamics: only edges into a reward parent"
        if g.graph.get("dropped"):
            note += f", the {g.graph['max_edges']} strongest ({g.graph['dropped']} weaker not drawn)"
    room = 20 + 7 * max((len(d["label"]) for _, d in g.nodes(data=True) if d["kind"] in ("state", "action")), default=4)
    width = max(700, 320 * slices + 2 * room)
    fig.update_layout(
        title=dict(text=f"{title}<br><sup>{note}</sup>" if title else f"<sup>{note}</sup>", font=dict(size=15)),
        plot_bgcolor="white", hovermode="closest", height=max(420, 26 * n_rows + 260), width=width,
        margin=dict(l=room, r=room if slices > 1 else 40, t=88 + 22 * note.count("<br>"), b=20),
        legend=dict(orientation="h", x=0, y=-0.02, yanchor="top", font=dict(size=11), tracegroupgap=4),
        xaxis=dict(tickvals=list(range(slices)), ticktext=[f"t{'' if t == 0 else f'+{t}'}" for t in range(slices)],
                   side="top", showgrid=False, zeroline=False,
                   range=[-0.06, slices - 1 + REWARD_X_OFFSET + 0.06 + (0.3 if "R" in g else 0)]),
        yaxis=dict(showticklabels=False, showgrid=False, zeroline=False), annotations=annotations)


def _groups_note(g: nx.DiGraph, shown: int = 4) -> str:
    """A line per confirmed group that holds drawn edges, naming it and its first members."""
    groups: dict[str, list[str]] = {}
    for u, _v, d in g.edges(data=True):
        if d.get("evidence") == "in a confirmed group" and d.get("group"):
            members = groups.setdefault(d["group"], [])
            if g.nodes[u]["label"] not in members:
                members.append(g.nodes[u]["label"])
    return "".join(f"<br>{group_words(gid, members, shown)}" for gid, members in sorted(groups.items()))


def _legend_edges(fig: go.Figure, g: nx.DiGraph) -> None:
    """What an edge's width and opacity mean: the evidence's states for the reward's edges where
    the checkpoint has evidence; P(edge), a training quantity, for the rest."""
    has_evidence = any("evidence" in d for _, _, d in g.edges(data=True))
    if has_evidence:
        for i, (state, (w, a)) in enumerate(EVIDENCE_STYLE.items()):
            fig.add_trace(go.Scatter(x=[None], y=[None], mode="lines", name=EVIDENCE_WORDS[state], legendgroup="ev",
                                     legendgrouptitle_text="edges into r: the evidence" if i == 0 else None,
                                     line=dict(width=w, color=WITHIN_COLOR.format(a=a))))
    for i, p_edge in enumerate((0.25, 0.5, 1.0)):
        fig.add_trace(go.Scatter(x=[None], y=[None], mode="lines", name=f"P(edge) = {p_edge:g}", legendgroup="p",
                                 legendgrouptitle_text=("dynamics edges: P(edge), a training quantity" if has_evidence
                                                        else "P(edge), a training quantity") if i == 0 else None,
                                 line=dict(width=edge_width(p_edge), color=(LAGGED_COLOR if has_evidence else
                                                                           WITHIN_COLOR).format(a=edge_opacity(p_edge)))))
