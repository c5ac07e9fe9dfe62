"""The summary graph (:func:`grd_viz.view.graph.summary_graph`), drawn as tigramite's
``plot_graph`` draws one: a node per variable on a circle around the reward, curved arcs labelled
by lag."""

from __future__ import annotations

import networkx as nx
import numpy as np
import plotly.graph_objects as go

from grd_viz.view.figures.dag import edge_evidence_text
from grd_viz.view.style import EVIDENCE_STYLE, EVIDENCE_WORDS, KIND_STYLE, REDISTRIBUTED, WITHIN_COLOR, edge_look


def _curve(p0, p1, bend: float = 0.18, n: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A quadratic Bezier from p0 to p1, bowed to the left of the direction of travel (so u->v
    and v->u do not overlap)."""
    (x0, y0), (x1, y1) = p0, p1
    mx, my = (x0 + x1) / 2 - bend * (y1 - y0), (y0 + y1) / 2 + bend * (x1 - x0)
    t = np.linspace(0, 1, n)
    return ((1 - t) ** 2 * x0 + 2 * (1 - t) * t * mx + t ** 2 * x1,
            (1 - t) ** 2 * y0 + 2 * (1 - t) * t * my + t ** 2 * y1)


def summary_figure(g: nx.DiGraph, title: str = "") -> go.Figure:
    """The summary graph drawn as tigramite's ``plot_graph`` draws one: a node per variable on a
    circle around the reward, curved arcs coloured and sized by P(edge) and labelled by lag (0:
    into r_t, 1: into the next state), a node's persistence (its self-loop's P) as its fill."""
    others = [n for n in g.nodes if g.nodes[n]["kind"] != "reward"]
    angle = {n: np.pi / 2 - 2 * np.pi * i / max(len(others), 1) for i, n in enumerate(others)}
    pos = {n: (np.cos(a), np.sin(a)) for n, a in angle.items()}
    pos.update({n: (0.0, 0.0) for n in g.nodes if g.nodes[n]["kind"] == "reward"})
    fig = go.Figure()
    annotations = _arcs(fig, g, pos) + _labels(g, others, angle)
    _nodes(fig, g, pos)
    note = _legend(fig, g)
    if g.graph.get("dropped"):
        note += f" · {g.graph['dropped']} weaker arcs left out"
    if g.graph.get("evidence") == "not calibrated":
        note += "<br><b>the evidence is NOT CALIBRATED on this run</b>: its placebos pass too often"
    fig.update_layout(title=dict(text=f"{title}<br><sup>{note}</sup>"), plot_bgcolor="white", width=900, height=820,
                      xaxis=dict(visible=False, range=[-1.75, 1.75]), annotations=annotations,
                      yaxis=dict(visible=False, range=[-1.4, 1.4],
                                 scaleanchor="x"), margin=dict(l=20, r=120, t=80, b=20))
    return fig


#: The colour scale of P(edge) on an arc into r without evidence.
ARC_SCALE = "Reds"


def _arcs(fig: go.Figure, g: nx.DiGraph, pos: dict) -> list[dict]:
    """Every arc but the self-loops as a curve with an arrowhead and its lag: into r by its evidence
    (or the Reds scale of P(edge)), the dynamics by the Greys one, lighter. Returns the annotations."""
    import plotly.colors as pc

    annotations = []
    for u, v, d in g.edges(data=True):
        if u == v:
            continue
        xs, ys = _curve(pos[u], pos[v])
        if g.nodes[v]["kind"] == "reward":  # stop short of the reward, whose label sits on top
            keep = np.hypot(xs, ys) > 0.16
            xs, ys = xs[keep], ys[keep]
        width, alpha = edge_look(d)
        if "evidence" in d:
            color = WITHIN_COLOR.format(a=alpha)
        elif d["lag"] == 0:
            color = pc.sample_colorscale(ARC_SCALE, [0.25 + 0.75 * d["prob"]])[0]
        else:
            color = pc.sample_colorscale("Greys", [0.15 + 0.5 * d["prob"]])[0]
        text = (f"{g.nodes[u]['label']} → {g.nodes[v]['label']}<br>lag {d['lag']}, P(edge) = {d['prob']:.3f}"
                + edge_evidence_text(d))
        fig.add_trace(go.Scatter(x=xs[:-2], y=ys[:-2], mode="lines", line=dict(width=width, color=color),
                                 hoverinfo="text", showlegend=False, text=text))
        annotations.append(dict(x=xs[-3], y=ys[-3], ax=xs[-6], ay=ys[-6], xref="x", yref="y", axref="x", ayref="y",
                                showarrow=True, arrowhead=2, arrowsize=1.0, arrowwidth=width,
                                arrowcolor=color, text=""))
        annotations.append(dict(x=xs[len(xs) // 2], y=ys[len(ys) // 2], text=str(d["lag"]), showarrow=False,
                                font=dict(size=9, color="#555"), bgcolor="rgba(255,255,255,0.6)"))
    return annotations


def _labels(g: nx.DiGraph, others: list, angle: dict) -> list[dict]:
    """Labels outside the circle, away from it, staggered where it runs flat; r_t in the middle."""
    out = []
    for i, n in enumerate(others):
        a = angle[n]
        flat = abs(np.sin(a)) > 0.75
        r = 1.1 + (0.09 if flat and i % 2 else 0.0)
        out.append(dict(x=r * np.cos(a), y=r * np.sin(a), text=g.nodes[n]["label"], showarrow=False,
                        font=dict(size=12), xanchor="left" if np.cos(a) > 0.35 else "right" if np.cos(a) < -0.35
                        else "center", yanchor="middle" if not flat else "bottom" if np.sin(a) > 0 else "top"))
    out.append(dict(x=0, y=0, text="<b>r_t</b>", showarrow=False, font=dict(size=14, color=REDISTRIBUTED),
                    bgcolor="rgba(255,255,255,0.9)"))
    return out


def _nodes(fig: go.Figure, g: nx.DiGraph, pos: dict) -> None:
    """The nodes, filled by their persistence (the self-loop's P(edge)), outlined by their kind."""
    loops = {u: d["prob"] for u, v, d in g.edges(data=True) if u == v}
    nodes = list(g.nodes)
    fig.add_trace(go.Scatter(
        x=[pos[n][0] for n in nodes], y=[pos[n][1] for n in nodes], mode="markers", showlegend=False, hoverinfo="text",
        hovertext=[f"{g.nodes[n]['label']}<br>persistence P(self-edge) = {loops.get(n, 0.0):.2f}" for n in nodes],
        marker=dict(size=22, symbol=[KIND_STYLE[g.nodes[n]["kind"]]["symbol"] for n in nodes],
                    color=[loops.get(n, 0.0) for n in nodes], colorscale="Blues", cmin=0, cmax=1,
                    colorbar=dict(title="persistence<br>P(self-edge)", x=1.02, len=0.45, y=0.75),
                    line=dict(width=2, color=[KIND_STYLE[g.nodes[n]["kind"]]["color"] for n in nodes]))))


def _legend(fig: go.Figure, g: nx.DiGraph) -> str:
    """The arcs' legend (their evidence's states, or P(edge)'s colour bar); returns the note under
    the title."""
    if any("evidence" in d for _, _, d in g.edges(data=True)):
        for state, (w, a) in EVIDENCE_STYLE.items():
            fig.add_trace(go.Scatter(x=[None], y=[None], mode="lines", name=EVIDENCE_WORDS[state],
                                     line=dict(width=w, color=WITHIN_COLOR.format(a=a))))
        fig.update_layout(legend=dict(title="arcs into r: the evidence", x=1.0, y=0.3, yanchor="top"))
        return "arcs into r: by their evidence; the dynamics' by P(edge) (a training quantity); labelled by lag"
    fig.add_trace(go.Scatter(x=[None], y=[None], mode="markers", showlegend=False, hoverinfo="skip",
                             marker=dict(colorscale=ARC_SCALE, cmin=0, cmax=1, color=[0.5], showscale=True,
                                         colorbar=dict(title="P(edge) into r<br>(grey: dynamics)", x=1.02,
                                                       len=0.45, y=0.25))))
    return ("arcs: P(edge) (a training quantity) by colour and width, labelled by lag (0: into r_t, 1: into the "
            "next state)")
