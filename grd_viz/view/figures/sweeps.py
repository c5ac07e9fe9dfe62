"""A sweep's figures: eval return over training per group, and how often each reward edge is kept
(or confirmed) across seeds."""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go

from grd_viz.view.style import PROB_SCALE, SWEEP_COLORS, rgba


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
                                 mode="lines", fill="toself", fillcolor=rgba(color, 0.15), line={"width": 0},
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
