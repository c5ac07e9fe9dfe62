"""Plotly figures of a learned model: the time-unrolled DAG, mask heatmaps, the evolution of edge
probabilities over training, the diff of two graphs, Figure A1, and what the model believes (the
dynamics model's predictions, imagined rollouts, interventions). No streamlit, no rerun."""

from __future__ import annotations

import networkx as nx
import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from grd_viz.model.causal import MASK_NAMES
from grd_viz.view.graph import REWARD_X_OFFSET, MaskSet, node_positions  # noqa: F401  (node_positions: re-exported)

KIND_STYLE = {
    "state": dict(symbol="circle", color="#4C78A8"),
    "action": dict(symbol="square", color="#54A24B"),
    "reward": dict(symbol="diamond", color="#E45756"),
    "return": dict(symbol="star", color="#B279A2"),
}
LAGGED_COLOR, WITHIN_COLOR = "rgba(60,60,60,{a})", "rgba(228,87,86,{a})"
MAX_ANNOTATED_EDGES = 1500


def edge_width(p: float) -> float:
    return 0.5 + 3.5 * p


def edge_opacity(p: float) -> float:
    return 0.25 + 0.75 * p


#: How a reward edge with evidence is drawn: (width, opacity) by its state. A reward edge without
#: evidence, and every dynamics edge, is drawn by P(edge).
EVIDENCE_STYLE = {"confirmed": (3.6, 1.0), "supported": (1.8, 0.85), "undecided": (1.2, 0.35),
                  "negligible": (0.9, 0.15)}
EVIDENCE_WORDS = {"confirmed": "confirmed by held-out episodes", "supported": "supported (p < 0.05, uncorrected)",
                  "undecided": "undecided: the data cannot tell",
                  "negligible": "negligible: below what the run can see"}


def edge_look(d: dict) -> tuple[float, float]:
    """(width, opacity) of a drawn edge: by its evidence where it has one, else by P(edge)."""
    if "evidence" in d:
        return EVIDENCE_STYLE[d["evidence"]]
    return edge_width(d["prob"]), edge_opacity(d["prob"])


def _edge_hover(g, u, v, d) -> str:
    text = (f"{g.nodes[u]['label']} (t={g.nodes[u]['slice']}) → {g.nodes[v]['label']} (t={g.nodes[v]['slice']})"
            f"<br>mask {d['mask']}  P(edge) = {d['prob']:.3f} (a training quantity)  greedy mask: "
            f"{'kept' if d['kept'] else 'dropped'}")
    if "evidence" in d:
        text += (f"<br>evidence: {EVIDENCE_WORDS[d['evidence']]}<br>effect {d['effect']:.2e} of the returns' variance "
                 f"[{d['effect_low']:.2e}, {d['effect_high']:.2e}] (90%), p {d['p']:.2g}")
    return text


def dag_figure(g: nx.DiGraph, title: str = "") -> go.Figure:
    """The time-unrolled DAG. One arrow annotation per drawn edge (named ``u->v``) while there are
    at most MAX_ANNOTATED_EDGES; beyond that, edges are line traces bucketed by probability."""
    pos = node_positions(g)
    fig = go.Figure()
    edges = list(g.edges(data=True))
    annotations = []
    if len(edges) <= MAX_ANNOTATED_EDGES:
        for u, v, d in edges:  # plain dicts, set once below: add_annotation one by one is quadratic
            (x0, y0), (x1, y1) = pos[u], pos[v]
            width, alpha = edge_look(d)
            # dynamics edges lighter than the edges into the reward, which are what the view is about
            alpha *= 0.35 if d["lag"] else 1.0
            color = (LAGGED_COLOR if d["lag"] else WITHIN_COLOR).format(a=round(alpha, 3))
            annotations.append(dict(x=x1, y=y1, ax=x0, ay=y0, xref="x", yref="y", axref="x", ayref="y",
                                    showarrow=True, arrowhead=2, arrowsize=0.7, arrowwidth=width,
                                    arrowcolor=color, standoff=7, startstandoff=7, text="", name=f"{u}->{v}",
                                    hovertext=_edge_hover(g, u, v, d)))
    else:  # large graphs: few traces, no per-edge objects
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
    for kind, style in KIND_STYLE.items():
        nodes = [(n, d) for n, d in g.nodes(data=True) if d["kind"] == kind]
        if not nodes:
            continue
        line_w = [3 if d.get("compact") else 1 for _, d in nodes]
        line_c = ["#F58518" if d.get("reward_parent") else ("#000000" if d.get("compact") else "#FFFFFF")
                  for _, d in nodes]
        hover = [f"{d['label']}<br>{kind} {d['index']}, t={d['slice']}"
                 + ("<br>reward parent" if d.get("reward_parent") else "")
                 + ("<br>in the policy state c^(s→π)" if d.get("compact") else "") for _, d in nodes]
        last = g.graph.get("slices", 1) - 1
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
    for name, color, width in (("reward parent (orange outline)", "#F58518", 3),
                               ("in the policy state c^(s→π) (black outline)", "#000000", 3)):
        fig.add_trace(go.Scatter(x=[None], y=[None], mode="markers", name=name, legendgroup="nodes",
                                 marker=dict(size=12, color="#4C78A8", line=dict(width=width, color=color))))
    _legend_edges(fig, g)
    slices = g.graph.get("slices", 1)
    n_rows = max(1, len({p[1] for p in pos.values()}))
    drawn = "the greedy mask" if g.graph.get("threshold", -1.0) < 0 else f"P(edge) >= {g.graph['threshold']:g}"
    note = f"edges drawn: {drawn}; red into the reward r, grey the dynamics"
    if g.graph.get("view") == "reward":
        note += "<br>the dynamics: only edges into a reward parent"
        if g.graph.get("dropped"):
            note += f", the {g.graph['max_edges']} strongest ({g.graph['dropped']} weaker not drawn)"
    # the labels' room beside the first and last columns, from the longest label (about 7 px a character)
    room = 20 + 7 * max((len(d["label"]) for _, d in g.nodes(data=True) if d["kind"] in ("state", "action")), default=4)
    width = max(700, 320 * slices + 2 * room)
    fig.update_layout(
        title=dict(text=f"{title}<br><sup>{note}</sup>" if title else f"<sup>{note}</sup>", font=dict(size=15)),
        plot_bgcolor="white", hovermode="closest", height=max(420, 26 * n_rows + 260), width=width,
        margin=dict(l=room, r=room if slices > 1 else 40, t=110, b=20),
        legend=dict(orientation="h", x=0, y=-0.02, yanchor="top", font=dict(size=11), tracegroupgap=4),
        xaxis=dict(tickvals=list(range(slices)), ticktext=[f"t{'' if t == 0 else f'+{t}'}" for t in range(slices)],
                   side="top", showgrid=False, zeroline=False,
                   range=[-0.06, slices - 1 + REWARD_X_OFFSET + 0.06 + (0.3 if "R" in g else 0)]),
        yaxis=dict(showticklabels=False, showgrid=False, zeroline=False), annotations=annotations)
    return fig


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


def _curve(p0, p1, bend: float = 0.18, n: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A quadratic Bezier from p0 to p1, bowed to the left of the direction of travel (so u->v
    and v->u do not overlap)."""
    (x0, y0), (x1, y1) = p0, p1
    mx, my = (x0 + x1) / 2 - bend * (y1 - y0), (y0 + y1) / 2 + bend * (x1 - x0)
    t = np.linspace(0, 1, n)
    return ((1 - t) ** 2 * x0 + 2 * (1 - t) * t * mx + t ** 2 * x1, (1 - t) ** 2 * y0 + 2 * (1 - t) * t * my + t ** 2 * y1)


def summary_figure(g: nx.DiGraph, title: str = "") -> go.Figure:
    """The summary graph drawn as tigramite's ``plot_graph`` draws one: a node per variable on a
    circle around the reward, curved arcs coloured and sized by P(edge) and labelled by lag (0:
    into r_t, 1: into the next state), a node's persistence (its self-loop's P) as its fill."""
    import plotly.colors as pc

    others = [n for n in g.nodes if g.nodes[n]["kind"] != "reward"]
    angle = {n: np.pi / 2 - 2 * np.pi * i / max(len(others), 1) for i, n in enumerate(others)}
    pos = {n: (np.cos(a), np.sin(a)) for n, a in angle.items()}
    pos.update({n: (0.0, 0.0) for n in g.nodes if g.nodes[n]["kind"] == "reward"})
    scale = "Reds"
    fig = go.Figure()
    annotations = []
    for u, v, d in g.edges(data=True):
        if u == v:
            continue
        xs, ys = _curve(pos[u], pos[v])
        if g.nodes[v]["kind"] == "reward":  # stop short of the reward, whose label sits on top
            keep = np.hypot(xs, ys) > 0.16
            xs, ys = xs[keep], ys[keep]
        width, alpha = edge_look(d)
        # into r: by its evidence (or the Reds scale of P(edge)); the dynamics: the Greys one, lighter
        if "evidence" in d:
            color = WITHIN_COLOR.format(a=alpha)
        elif d["lag"] == 0:
            color = pc.sample_colorscale(scale, [0.25 + 0.75 * d["prob"]])[0]
        else:
            color = pc.sample_colorscale("Greys", [0.15 + 0.5 * d["prob"]])[0]
        text = f"{g.nodes[u]['label']} → {g.nodes[v]['label']}<br>lag {d['lag']}, P(edge) = {d['prob']:.3f}"
        if "evidence" in d:
            text += (f"<br>{EVIDENCE_WORDS[d['evidence']]}<br>effect {d['effect']:.2e} "
                     f"[{d['effect_low']:.2e}, {d['effect_high']:.2e}], p {d['p']:.2g}")
        fig.add_trace(go.Scatter(x=xs[:-2], y=ys[:-2], mode="lines", line=dict(width=width, color=color),
                                 hoverinfo="text", showlegend=False, text=text))
        annotations.append(dict(x=xs[-3], y=ys[-3], ax=xs[-6], ay=ys[-6], xref="x", yref="y", axref="x", ayref="y",
                                showarrow=True, arrowhead=2, arrowsize=1.0, arrowwidth=width,
                                arrowcolor=color, text=""))
        annotations.append(dict(x=xs[len(xs) // 2], y=ys[len(ys) // 2], text=str(d["lag"]), showarrow=False,
                                font=dict(size=9, color="#555"), bgcolor="rgba(255,255,255,0.6)"))
    loops = {u: d["prob"] for u, v, d in g.edges(data=True) if u == v}
    nodes = list(g.nodes)
    for i, n in enumerate(others):  # labels outside the circle, away from it; staggered where it runs flat
        a = angle[n]
        flat = abs(np.sin(a)) > 0.75
        r = 1.1 + (0.09 if flat and i % 2 else 0.0)
        annotations.append(dict(x=r * np.cos(a), y=r * np.sin(a), text=g.nodes[n]["label"], showarrow=False,
                                font=dict(size=12), xanchor="left" if np.cos(a) > 0.35 else "right" if np.cos(a) < -0.35
                                else "center", yanchor="middle" if not flat else "bottom" if np.sin(a) > 0 else "top"))
    annotations.append(dict(x=0, y=0, text="<b>r_t</b>", showarrow=False, font=dict(size=14, color="#E45756"),
                            bgcolor="rgba(255,255,255,0.9)"))
    fig.add_trace(go.Scatter(
        x=[pos[n][0] for n in nodes], y=[pos[n][1] for n in nodes], mode="markers", showlegend=False, hoverinfo="text",
        hovertext=[f"{g.nodes[n]['label']}<br>persistence P(self-edge) = {loops.get(n, 0.0):.2f}" for n in nodes],
        marker=dict(size=22, symbol=[KIND_STYLE[g.nodes[n]["kind"]]["symbol"] for n in nodes],
                    color=[loops.get(n, 0.0) for n in nodes], colorscale="Blues", cmin=0, cmax=1,
                    colorbar=dict(title="persistence<br>P(self-edge)", x=1.02, len=0.45, y=0.75),
                    line=dict(width=2, color=[KIND_STYLE[g.nodes[n]["kind"]]["color"] for n in nodes]))))
    if any("evidence" in d for _, _, d in g.edges(data=True)):  # the arcs into r drawn by their evidence
        for state, (w, a) in EVIDENCE_STYLE.items():
            fig.add_trace(go.Scatter(x=[None], y=[None], mode="lines", name=EVIDENCE_WORDS[state],
                                     line=dict(width=w, color=WITHIN_COLOR.format(a=a))))
        fig.update_layout(legend=dict(title="arcs into r: the evidence", x=1.0, y=0.3, yanchor="top"))
        note = "arcs into r: by their evidence; the dynamics' by P(edge) (a training quantity); labelled by lag"
    else:
        fig.add_trace(go.Scatter(x=[None], y=[None], mode="markers", showlegend=False, hoverinfo="skip",
                                 marker=dict(colorscale=scale, cmin=0, cmax=1, color=[0.5], showscale=True,
                                             colorbar=dict(title="P(edge) into r<br>(grey: dynamics)", x=1.02,
                                                           len=0.45, y=0.25))))
        note = "arcs: P(edge) (a training quantity) by colour and width, labelled by lag (0: into r_t, 1: into the next state)"
    if g.graph.get("dropped"):
        note += f" · {g.graph['dropped']} weaker arcs left out"
    fig.update_layout(title=dict(text=f"{title}<br><sup>{note}</sup>"), plot_bgcolor="white", width=900, height=820,
                      xaxis=dict(visible=False, range=[-1.75, 1.75]), annotations=annotations,
                      yaxis=dict(visible=False, range=[-1.4, 1.4], scaleanchor="x"), margin=dict(l=20, r=120, t=80, b=20))
    return fig


#: P(edge)'s colours: from transparent (the page's own background shows, light or dark) to deep blue
PROB_SCALE = [[0.0, "rgba(76,120,168,0.04)"], [0.5, "rgba(66,146,198,0.6)"], [1.0, "rgb(8,48,107)"]]


def mask_heatmaps(ms: MaskSet, title: str = "") -> go.Figure:
    """The four masks coloured by P(edge); kept (greedy) edges marked with ●."""
    # the reward's column is one cell wide: its titles on two lines, clear of the next column's
    names = {"s2r": "state →<br>reward", "a2r": "action →<br>reward", "s2s": "state → next state",
             "a2s": "action → next state"}
    layout = {"s2r": (1, 1), "a2r": (2, 1), "s2s": (1, 2), "a2s": (2, 2)}
    # make_subplots fills the titles row by row: order them by the cell each mask is placed in
    fig = make_subplots(rows=2, cols=2, subplot_titles=[names[k] for k in sorted(MASK_NAMES, key=layout.get)],
                        column_widths=[0.25, 0.75], horizontal_spacing=0.06, vertical_spacing=0.2)
    for name in MASK_NAMES:
        p, kept = ms.probs[name], ms.greedy[name] > 0.5
        if p.ndim == 1:
            p, kept = p[:, None], kept[:, None]
            x = ["reward"]
        else:
            x = [f"next {l}" for l in ms.obs_labels]
        y = ms.obs_labels if name.startswith("s") else ms.act_labels
        fig.add_trace(go.Heatmap(z=p, x=x, y=y, zmin=0, zmax=1, colorscale=PROB_SCALE, name=name, xgap=1, ygap=1,
                                 text=np.where(kept, "●", ""), texttemplate="%{text}", showscale=name == "s2s",
                                 colorbar=dict(title=dict(text="P(edge)", side="right"), x=1.0, xpad=30, len=0.9),
                                 hovertemplate="%{y} → %{x}<br>P(edge) = %{z:.3f}<extra>" + name + "</extra>"),
                      *layout[name])
    small = ms.obs_dim + ms.act_dim <= 60  # every label while they fit (plotly skips every other one)
    for r, c in layout.values():
        # the right column's rows are the left one's (states, actions): labelled once, at the left, so
        # a narrow page does not print them over the reward's column (hover still names them)
        fig.update_yaxes(autorange="reversed", row=r, col=c, showticklabels=c == 1,
                         **({"dtick": 1, "tickfont_size": 12} if small else {}))
        fig.update_xaxes(row=r, col=c, tickangle=-55, **({"dtick": 1, "tickfont_size": 12} if small else {}))
    longest = max((len(l) for l in [*ms.obs_labels, *ms.act_labels]), default=4) + 5  # "next " + label
    fig.update_layout(title=dict(text=title, font=dict(size=15)), height=max(520, 28 * (ms.obs_dim + ms.act_dim) + 300 + 6 * longest),
                      width=max(820, 26 * ms.obs_dim + 620), margin=dict(r=110, b=20 + 6 * longest))
    return fig


def evolution_figure(history: dict, obs_labels: list[str], act_labels: list[str], mask: str = "s2r") -> go.Figure:
    """P(edge) of every reward-parent candidate over training (a line per dimension)."""
    if mask not in ("s2r", "a2r"):
        raise ValueError("evolution_figure draws s2r or a2r")
    steps = [int(s) for s in history.step.tolist()]
    probs = history.probs[mask].float().numpy() if len(steps) else np.zeros((0, 0))
    labels = obs_labels if mask == "s2r" else act_labels
    fig = go.Figure()
    for i, label in enumerate(labels):
        fig.add_trace(go.Scatter(x=steps, y=probs[:, i] if len(steps) else [], mode="lines+markers", name=label))
    fig.add_hline(y=0.5, line_dash="dot", line_color="gray")
    fig.update_layout(title=f"P(edge) over training: {'state' if mask == 's2r' else 'action'} → reward",
                      xaxis_title="environment step", yaxis_title="P(edge)", yaxis_range=[0, 1])
    return fig


def evolution_heatmap(history: dict, obs_labels: list[str], act_labels: list[str], mask: str = "s2r") -> go.Figure:
    """P(edge) over training as a heatmap: evaluation step (x) by dimension (y). For s2r / a2r."""
    if mask not in ("s2r", "a2r"):
        raise ValueError("evolution_heatmap draws s2r or a2r")
    steps = [int(s) for s in history.step.tolist()]
    labels = obs_labels if mask == "s2r" else act_labels
    z = history.probs[mask].float().numpy().T if len(steps) else np.zeros((len(labels), 0))
    fig = go.Figure(go.Heatmap(z=z, x=steps, y=labels, zmin=0, zmax=1, colorscale=PROB_SCALE,
                               colorbar=dict(title=dict(text="P(edge)", side="right")),
                               hovertemplate="step %{x}<br>%{y}<br>P(edge) = %{z:.3f}<extra></extra>"))
    fig.update_layout(title=f"P(edge) over training: {'state' if mask == 's2r' else 'action'} → reward",
                      xaxis_title="environment step", yaxis={"autorange": "reversed"},
                      height=max(300, 18 * len(labels) + 150))
    return fig


def diff_figure(diff: dict, title: str = "graph diff (b − a)") -> go.Figure:
    """Probability changes, largest first; gained edges green, lost red, others gray."""
    gained = {(r["mask"], tuple(r["index"])) for r in diff["gained"]}
    lost = {(r["mask"], tuple(r["index"])) for r in diff["lost"]}
    rows = diff["changed"][:40]
    colors = ["#54A24B" if (r["mask"], tuple(r["index"])) in gained else
              "#E45756" if (r["mask"], tuple(r["index"])) in lost else "#9D9D9D" for r in rows]
    fig = go.Figure(go.Bar(x=[r["delta"] for r in rows], y=[f"{r['source']} → {r['target']}" for r in rows],
                           orientation="h", marker_color=colors,
                           hovertext=[f"{r['mask']}: {r['prob_a']:.3f} → {r['prob_b']:.3f}" for r in rows]))
    fig.update_layout(title=title, xaxis_title="Δ P(edge)", yaxis=dict(autorange="reversed"),
                      height=max(300, 22 * len(rows) + 120))
    return fig


#: Figure A1 opens on the first steps of a long episode (a 1000-step zigzag is unreadable); the
#: range slider under it holds the whole episode.
FIGURE_A1_WINDOW = 150


def compared_stats(data, others: dict[str, list[float]] | None) -> dict[str, dict[str, float]]:
    """corr, MSE and sum of each other model's r~ against the episode's grounded reward."""
    from grd_viz.view.rollout import summarize

    out = {}
    for name, values in (others or {}).items():
        s = summarize(0, data.seed, data.grounded, np.asarray(values, np.float64))
        out[name] = {"corr": s.corr, "mse": s.mse, "sum": s.redistributed_return}
    return out


def figure_a1(data, title: str = "", others: dict[str, list[float]] | None = None,
              interactive: bool = True, mark: int | None = None) -> go.Figure:
    """The paper's Figure A1 for one episode (:class:`grd_viz.view.rollout.EpisodeData`): the
    redistributed reward r~_t beside the grounded r_t, with the episode's figures in the title and
    each compared model's corr and MSE in its legend entry, the legend under the plot. ``interactive``:
    a long episode opens on its first steps with a range slider over all of them; else (a static
    image) every step shows. ``mark``: a step marked by a vertical line (the frame shown beside it)."""
    t = np.arange(len(data.grounded))
    fig = go.Figure()
    fig.add_trace(go.Scatter(x=t, y=data.grounded, name="grounded r_t (env, dense)", line={"color": "#6e6e6e"}))
    s = data.summary
    if data.redistributed is not None:
        fig.add_trace(go.Scatter(x=t, y=data.redistributed, line={"color": "#E45756"},
                                 name=f"redistributed r~_t (corr {s.corr:.3f}, mse {s.mse:.3g})"))
    for name, st in compared_stats(data, others).items():
        fig.add_trace(go.Scatter(x=t, y=others[name], line={"dash": "dot"},
                                 name=f"redistributed: {name} (corr {st['corr']:.3f}, mse {st['mse']:.3g})"))
    sub = f"return {s.grounded_return:.1f}"
    if data.redistributed is not None:
        sub += f" · sum r~ {s.redistributed_return:.1f} · corr {s.corr:.3f} · mse {s.mse:.3g}"
    else:
        sub += " · this method has no per-step reward model"
    xaxis = {"title": "step t"}
    if interactive and len(t) > FIGURE_A1_WINDOW + 50:
        start = 0 if mark is None else max(0, min(mark - FIGURE_A1_WINDOW // 2, len(t) - FIGURE_A1_WINDOW))
        xaxis.update(range=[start, start + FIGURE_A1_WINDOW], rangeslider={"visible": True, "thickness": 0.1})
        sub += f"<br>steps {start}-{start + FIGURE_A1_WINDOW} of {len(t)} (the slider below holds them all)"
    if mark is not None:
        fig.add_vline(x=mark, line={"color": "#333", "width": 1, "dash": "dot"})
    sub = sub.replace("<br>", "</sup><br><sup>")  # a line of its own: one long line runs off a narrow page
    fig.update_layout(title=dict(text=f"{title}<br><sup>seed {data.seed} · {sub}</sup>", font=dict(size=15)),
                      xaxis=xaxis, yaxis_title="reward", template="plotly_white",
                      margin={"t": 100, "b": 150 if xaxis.get("rangeslider") else 80},
                      legend={"orientation": "h", "x": 0, "y": -0.45 if xaxis.get("rangeslider") else -0.18,
                              "yanchor": "top"}, height=520 if xaxis.get("rangeslider") else 480)
    return fig


def figure_a1_csv(data, others: dict[str, list[float]] | None = None) -> str:
    """Figure A1's data, a row per step: t, r_t, r~_t and each compared model's r~_t."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    names = list(others or {})
    w.writerow(["t", "grounded", "redistributed", *names])
    for t in range(len(data.grounded)):
        red = "" if data.redistributed is None else repr(float(data.redistributed[t]))
        w.writerow([t, repr(float(data.grounded[t])), red, *[repr(float(others[n][t])) for n in names]])
    return buf.getvalue()


# actual: black dots; predicted: a mid blue line in its light band (they never look alike)
DYN_COLORS = {"actual": "#111111", "predicted": "#1f77b4", "band": "rgba(31,119,180,0.15)", "imagined": "#F58518",
              "edited": "#E45756"}


def dynamics_figure(data, pred, labels: list[str], dims: list[int], imagined: np.ndarray | None = None,
                    horizon: int = 0, edited=None, title: str = "") -> go.Figure:
    """Predicted vs actual next state, one row per state dim in ``dims``: phi_dyn's mixture mean
    of s_{t+1} with a band of +-2 std (:class:`grd_viz.view.beliefs.Prediction`), the actual s_{t+1},
    and optionally the states imagined ``horizon`` steps ahead from each real s_{kH} and an
    edited model's prediction. x is the step t+1 of the predicted state."""
    x = np.arange(1, len(data.next_obs) + 1)
    fig = make_subplots(rows=len(dims), cols=1, shared_xaxes=True, vertical_spacing=min(0.08, 0.3 / max(len(dims), 1)),
                        subplot_titles=[labels[j] for j in dims])
    for row, j in enumerate(dims, start=1):
        first = row == 1
        fig.add_trace(go.Scatter(x=x, y=pred.upper[:, j], line={"width": 0}, hoverinfo="skip", showlegend=False,
                                 legendgroup="band"), row=row, col=1)
        fig.add_trace(go.Scatter(x=x, y=pred.lower[:, j], line={"width": 0}, fill="tonexty",
                                 fillcolor=DYN_COLORS["band"], name="predicted mean ± 2 std", legendgroup="band",
                                 showlegend=first, hoverinfo="skip"), row=row, col=1)
        fig.add_trace(go.Scatter(x=x, y=pred.mean[:, j], line={"color": DYN_COLORS["predicted"], "width": 1.5},
                                 name="predicted next state (one step, mixture mean)", legendgroup="pred",
                                 showlegend=first), row=row, col=1)
        fig.add_trace(go.Scatter(x=x, y=data.next_obs[:, j], mode="markers", marker={"color": DYN_COLORS["actual"],
                                                                                     "size": 3},
                                 name="actual next state", legendgroup="actual", showlegend=first), row=row, col=1)
        if imagined is not None:
            fig.add_trace(go.Scatter(x=x, y=imagined[:, j], line={"color": DYN_COLORS["imagined"], "width": 1.2,
                                                                  "dash": "dot"},
                                     name=f"imagined: {horizon} steps on from every {horizon}-th real state", legendgroup="im",
                                     showlegend=first), row=row, col=1)
        if edited is not None:
            fig.add_trace(go.Scatter(x=x, y=edited.mean[:, j], line={"color": DYN_COLORS["edited"], "width": 1.2},
                                     name="predicted by the edited model", legendgroup="edited",
                                     showlegend=first), row=row, col=1)
    fig.update_xaxes(title_text="step t+1", row=len(dims), col=1)
    if len(x) > FIGURE_A1_WINDOW + 50:
        fig.update_xaxes(range=[0, FIGURE_A1_WINDOW])
        title += f"<br><sup>steps 0-{FIGURE_A1_WINDOW} of {len(x)}: zoom out or pan to see the rest</sup>"
    height = 230 + 190 * len(dims)
    # the legend under the plot: above it, it wraps into the title on a narrow page
    fig.update_layout(height=height, template="plotly_white", title=title, margin={"t": 90, "b": 150},
                      legend={"orientation": "h", "x": 0, "y": -56 / height, "yanchor": "top"})
    return fig


def imagined_figure(data, im, real_reward: np.ndarray, labels: list[str], dims: list[int], title: str = "") -> go.Figure:
    """An imagined rollout (:class:`grd_viz.view.beliefs.Imagined`) against the real one from the
    same state: one row per dim in ``dims``, then r~ on both (and the grounded r_t)."""
    h = len(im.action)
    t = np.arange(im.start, im.start + h + 1)
    real = data.obs[im.start:im.start + h + 1]
    if len(real) < h + 1:  # the episode ended: its last next state closes the real curve
        real = np.concatenate([real, data.next_obs[-1:]])[:h + 1]
    fig = make_subplots(rows=len(dims) + 1, cols=1, shared_xaxes=True, vertical_spacing=0.06,
                        subplot_titles=[labels[j] for j in dims] + ["reward"])
    for row, j in enumerate(dims, start=1):
        fig.add_trace(go.Scatter(x=t[:len(real)], y=real[:, j], name="real rollout", line={"color": DYN_COLORS["actual"]},
                                 legendgroup="real", showlegend=row == 1), row=row, col=1)
        fig.add_trace(go.Scatter(x=t, y=im.obs[:, j], name="imagined (learned dynamics + policy)",
                                 line={"color": DYN_COLORS["imagined"]}, legendgroup="im", showlegend=row == 1),
                      row=row, col=1)
    r = len(dims) + 1
    tr = t[:-1]
    fig.add_trace(go.Scatter(x=tr, y=data.grounded[im.start:im.start + h], name="grounded r_t (real)",
                             line={"color": "#9a9a9a"}), row=r, col=1)
    fig.add_trace(go.Scatter(x=tr, y=real_reward[im.start:im.start + h], name="r~ on the real states",
                             line={"color": DYN_COLORS["edited"]}), row=r, col=1)
    fig.add_trace(go.Scatter(x=tr, y=im.reward, name="r~ on the imagined states",
                             line={"color": DYN_COLORS["imagined"], "dash": "dot"}), row=r, col=1)
    fig.update_xaxes(title_text="step t", row=r, col=1)
    height = 260 + 180 * (len(dims) + 1)
    fig.update_layout(height=height, template="plotly_white", title=title, margin={"t": 90, "b": 150},
                      legend={"orientation": "h", "x": 0, "y": -56 / height, "yanchor": "top"})
    return fig


def intervention_figure(data, original: np.ndarray, edited: np.ndarray, what: str, at: int | None = None) -> go.Figure:
    """r~ over an episode as learned and under an intervention, beside the grounded r_t; their
    sums in the legend."""
    t = np.arange(len(original))
    fig = go.Figure()
    fig.add_trace(go.Scatter(x=t, y=data.grounded, name=f"grounded r_t (sum {np.sum(data.grounded):.1f})",
                             line={"color": "#9a9a9a"}))
    fig.add_trace(go.Scatter(x=t, y=original, name=f"r~_t as learned (sum {np.sum(original):.1f})",
                             line={"color": DYN_COLORS["predicted"]}))
    fig.add_trace(go.Scatter(x=t, y=edited, name=f"r~_t with {what} (sum {np.sum(edited):.1f})",
                             line={"color": DYN_COLORS["edited"]}))
    if at is not None:
        fig.add_vline(x=at, line={"color": "#E45756", "dash": "dash", "width": 1})
    xaxis = {"title": "step t"}
    if len(t) > FIGURE_A1_WINDOW + 50:
        xaxis.update(range=[0, FIGURE_A1_WINDOW], rangeslider={"visible": True, "thickness": 0.12})
    fig.update_layout(template="plotly_white", xaxis=xaxis, yaxis_title="reward", margin={"t": 80},
                      title=dict(text=f"r~ with {what}<br><sup>sum r~ {np.sum(edited):.1f} vs {np.sum(original):.1f} "
                                      f"as learned ({np.sum(edited) - np.sum(original):+.1f})</sup>", font=dict(size=15)),
                      legend={"orientation": "h", "x": 0, "y": -0.32 if xaxis.get("rangeslider") else -0.18,
                              "yanchor": "top"}, height=480)
    return fig


SWEEP_COLORS = ("#E45756", "#4C78A8", "#F58518", "#72B7B2", "#54A24B", "#B279A2", "#9D9D9D", "#EECA3B")


def _rgba(hex_color: str, alpha: float) -> str:
    h = hex_color.lstrip("#")
    return f"rgba({int(h[0:2], 16)},{int(h[2:4], 16)},{int(h[4:6], 16)},{alpha})"


def sweep_curves_figure(curves: dict[str, dict], title: str = "") -> go.Figure:
    """Eval return over training per group: the mean over seeds with a band of ±1 std
    (``grd_viz.sweep.results.curves`` per group); hover gives the seeds that reached each step."""
    fig = go.Figure()
    for i, (group, c) in enumerate(curves.items()):
        color = SWEEP_COLORS[i % len(SWEEP_COLORS)]
        x, m, sd = c["step"], c["mean"], c["std"]
        if len(x) == 0:
            continue
        fig.add_trace(go.Scatter(x=np.concatenate([x, x[::-1]]), y=np.concatenate([m + sd, (m - sd)[::-1]]),
                                 mode="lines", fill="toself", fillcolor=_rgba(color, 0.15), line={"width": 0},
                                 hoverinfo="skip", legendgroup=group, showlegend=False))
        # a dash of its own too: groups that learn alike draw one over the other
        fig.add_trace(go.Scatter(x=x, y=m, name=f"{group} (seeds: {int(c['n'].max())})", mode="lines+markers",
                                 line={"color": color, "dash": ("solid", "dash", "dot", "dashdot")[i % 4]},
                                 marker={"color": color, "size": 6},
                                 legendgroup=group, customdata=np.stack([sd, c["n"]], axis=1),
                                 hovertemplate="step %{x}<br>mean %{y:.1f} ± %{customdata[0]:.1f}"
                                               "<br>%{customdata[1]} seeds<extra>" + group + "</extra>"))
    fig.update_layout(title=title, xaxis_title="environment steps", yaxis_title="eval return (mean ± std over seeds)",
                      template="plotly_white", legend={"orientation": "h", "x": 0, "y": -0.2})
    return fig


def agreement_figure(groups: list[str], labels: list[str], frac: np.ndarray, counts: list[int],
                     title: str = "", what: str = "kept") -> go.Figure:
    """How often each reward edge is kept (or ``what``: confirmed) across seeds: one row per group,
    one column per state dim and action (grd_viz.sweep.results.edge_agreement)."""
    rows = [f"{g}<br>{n} seeds".replace(" · ", "<br>", 1) for g, n in zip(groups, counts)]  # narrow: one fact a line
    fig = go.Figure(go.Heatmap(z=frac, x=labels, y=rows, zmin=0, zmax=1, colorscale=PROB_SCALE,
                               text=[[f"{v:.0%}" for v in r] for r in frac], texttemplate="%{text}",
                               colorbar={"title": f"{what} in"},
                               hovertemplate="%{y}<br>%{x} -> r: " + what + " in %{z:.0%} of seeds<extra></extra>"))
    fig.update_layout(title=title, template="plotly_white", height=220 + 56 * len(rows),
                      xaxis={"tickangle": -40, "automargin": True}, yaxis={"automargin": True, "autorange": "reversed"},
                      margin={"l": 20, "b": 40, "t": 60})
    return fig


STATIC_FORMATS = (".png", ".svg", ".pdf")
CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome")


def write_static(fig: go.Figure, path, width: int | None = None, height: int | None = None, scale: float = 2.0) -> None:
    """PNG / SVG / PDF through plotly's kaleido, which drives a Chromium; Debian's chromium is used
    when no browser is configured (BROWSER_PATH). A missing piece is a GrdVizError saying which."""
    import os
    from pathlib import Path

    from grd_viz.errors import GrdVizError

    try:
        import kaleido  # noqa: F401
    except ImportError:
        raise GrdVizError(f"{path}: static images need kaleido (pip install kaleido); or write .html") from None
    if not os.environ.get("BROWSER_PATH"):
        found = next((c for c in CHROMIUM_CANDIDATES if Path(c).exists()), None)
        if found is None:
            raise GrdVizError(f"{path}: static images need a Chromium for kaleido (apt install chromium, or set "
                              f"BROWSER_PATH); or write .html")
        os.environ["BROWSER_PATH"] = found
    try:
        fig.write_image(str(path), width=width, height=height, scale=scale if str(path).endswith(".png") else 1)
    except Exception as e:  # kaleido / the browser failing: one line, not its traceback
        raise GrdVizError(f"{path}: static export failed ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None


EVIDENCE_COLORS = ["#e6e6e6", "#a9a9a9", "#e8836c", "#b2182b"]  # negligible, undecided, supported, confirmed


def evidence_history_figure(history, obs_labels: list[str], act_labels: list[str]) -> go.Figure:
    """The evidence of each reward edge at each evaluation: one row per edge (state dims, then
    actions), its state as the cell's colour, its effect and p on hover; grey where none was taken."""
    from grd_viz.learn.evidence import STATES

    h = history.evidence
    steps = [int(x) for x in history.step.tolist()]
    labels = [f"{l} → r" for l in [*obs_labels, *act_labels]]
    z = h["state"].float().numpy().T if h else np.zeros((len(labels), 0))
    eff = h["effect"].numpy().T if h else z
    pv = h["p"].numpy().T if h else z
    text = [[("no evidence taken" if z[i, j] < 0 else f"{STATES[int(z[i, j])]}<br>effect {eff[i, j]:.2e}, p {pv[i, j]:.2g}")
             for j in range(z.shape[1])] for i in range(z.shape[0])]
    scale = [[0.0, "#ffffff"], [0.2, "#ffffff"]]
    for k, c in enumerate(EVIDENCE_COLORS):
        scale += [[0.2 + 0.2 * k, c], [0.2 + 0.2 * (k + 1), c]]
    fig = go.Figure(go.Heatmap(z=z, x=steps, y=labels, zmin=-1, zmax=4, colorscale=scale, text=text,
                               hovertemplate="%{y}, step %{x}<br>%{text}<extra></extra>", xgap=1, ygap=1,
                               colorbar=dict(title="evidence", tickvals=[-0.5, 0.5, 1.5, 2.5, 3.5],
                                             ticktext=["none", *STATES], len=0.8)))
    fig.update_layout(title="The evidence of each reward edge over training", template="plotly_white",
                      height=max(260, 22 * len(labels) + 120), xaxis_title="environment step",
                      yaxis={"autorange": "reversed", "automargin": True}, margin={"t": 50, "l": 10})
    return fig
