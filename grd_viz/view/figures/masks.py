"""The masks as data a reader scans: P(edge) as heatmaps with the greedy mask marked, P(edge) and
the evidence of each reward edge over training, and the diff of two graphs."""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from grd_viz.model.causal import MASK_NAMES
from grd_viz.view.graph import MaskSet
from grd_viz.view.style import EVIDENCE_COLORS, GAINED, LOST, PROB_SCALE, UNCHANGED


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
        p, kept = ms.probs[name], ms.kept(name)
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
    fig.update_layout(title=dict(text=title, font=dict(size=15)),
                      height=max(520, 28 * (ms.obs_dim + ms.act_dim) + 300 + 6 * longest),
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
    colors = [GAINED if (r["mask"], tuple(r["index"])) in gained else
              LOST if (r["mask"], tuple(r["index"])) in lost else UNCHANGED for r in rows]
    fig = go.Figure(go.Bar(x=[r["delta"] for r in rows], y=[f"{r['source']} → {r['target']}" for r in rows],
                           orientation="h", marker_color=colors,
                           hovertext=[f"{r['mask']}: {r['prob_a']:.3f} → {r['prob_b']:.3f}" for r in rows]))
    fig.update_layout(title=title, xaxis_title="Δ P(edge)", yaxis=dict(autorange="reversed"),
                      height=max(300, 22 * len(rows) + 120))
    return fig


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
    text = [[("no evidence taken" if z[i, j] < 0 else
              f"{STATES[int(z[i, j])]}<br>effect {eff[i, j]:.2e}, p {pv[i, j]:.2g}")
             for j in range(z.shape[1])] for i in range(z.shape[0])]
    n = len(STATES) + 1  # "none", then the states by their codes
    scale = [[0.0, "#ffffff"], [1 / n, "#ffffff"]]
    for k, state in enumerate(STATES):
        scale += [[(k + 1) / n, EVIDENCE_COLORS[state]], [(k + 2) / n, EVIDENCE_COLORS[state]]]
    fig = go.Figure(go.Heatmap(z=z, x=steps, y=labels, zmin=-1, zmax=len(STATES), colorscale=scale, text=text,
                               hovertemplate="%{y}, step %{x}<br>%{text}<extra></extra>", xgap=1, ygap=1,
                               colorbar=dict(title="evidence", tickvals=[k - 0.5 for k in range(n)],
                                             ticktext=["none", *STATES], len=0.8)))
    fig.update_layout(title="The evidence of each reward edge over training", template="plotly_white",
                      height=max(260, 22 * len(labels) + 120), xaxis_title="environment step",
                      yaxis={"autorange": "reversed", "automargin": True}, margin={"t": 50, "l": 10})
    return fig
