"""What the learned dynamics model believes: its one-step predictions of every state dim beside the
actual next state, and rollouts imagined under it and the policy."""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from grd_viz.view.figures.rewards import FIGURE_A1_WINDOW
from grd_viz.view.style import DYN_COLORS, GROUNDED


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
                                     name=f"imagined: {horizon} steps on from every {horizon}-th real state",
                                     legendgroup="im",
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


def imagined_figure(data, im, real_reward: np.ndarray, labels: list[str], dims: list[int],
                    title: str = "") -> go.Figure:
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
        fig.add_trace(go.Scatter(x=t[:len(real)], y=real[:, j], name="real rollout",
                                 line={"color": DYN_COLORS["actual"]},
                                 legendgroup="real", showlegend=row == 1), row=row, col=1)
        fig.add_trace(go.Scatter(x=t, y=im.obs[:, j], name="imagined (learned dynamics + policy)",
                                 line={"color": DYN_COLORS["imagined"]}, legendgroup="im", showlegend=row == 1),
                      row=row, col=1)
    r = len(dims) + 1
    tr = t[:-1]
    fig.add_trace(go.Scatter(x=tr, y=data.grounded[im.start:im.start + h], name="grounded r_t (real)",
                             line={"color": GROUNDED}), row=r, col=1)
    fig.add_trace(go.Scatter(x=tr, y=real_reward[im.start:im.start + h], name="r~ on the real states",
                             line={"color": DYN_COLORS["edited"]}), row=r, col=1)
    fig.add_trace(go.Scatter(x=tr, y=im.reward, name="r~ on the imagined states",
                             line={"color": DYN_COLORS["imagined"], "dash": "dot"}), row=r, col=1)
    fig.update_xaxes(title_text="step t", row=r, col=1)
    height = 260 + 180 * (len(dims) + 1)
    fig.update_layout(height=height, template="plotly_white", title=title, margin={"t": 90, "b": 150},
                      legend={"orientation": "h", "x": 0, "y": -56 / height, "yanchor": "top"})
    return fig
