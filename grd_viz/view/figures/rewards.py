"""Rewards over an episode: the paper's Figure A1 (the redistributed reward r~_t beside the
grounded r_t), its data as CSV, and r~ under an intervention on the learned model."""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go

from grd_viz.view.style import CURSOR, EDITED, GROUNDED, REDISTRIBUTED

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
    fig.add_trace(go.Scatter(x=t, y=data.grounded, name="grounded r_t (env, dense)", line={"color": GROUNDED}))
    s = data.summary
    if data.redistributed is not None:
        fig.add_trace(go.Scatter(x=t, y=data.redistributed, line={"color": REDISTRIBUTED},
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


def intervention_figure(data, original: np.ndarray, edited: np.ndarray, what: str, at: int | None = None) -> go.Figure:
    """r~ over an episode as learned and under an intervention, beside the grounded r_t; their
    sums in the legend."""
    t = np.arange(len(original))
    fig = go.Figure()
    fig.add_trace(go.Scatter(x=t, y=data.grounded, name=f"grounded r_t (sum {np.sum(data.grounded):.1f})",
                             line={"color": GROUNDED}))
    fig.add_trace(go.Scatter(x=t, y=original, name=f"r~_t as learned (sum {np.sum(original):.1f})",
                             line={"color": REDISTRIBUTED}))
    fig.add_trace(go.Scatter(x=t, y=edited, name=f"r~_t with {what} (sum {np.sum(edited):.1f})",
                             line={"color": EDITED}))
    if at is not None:
        fig.add_vline(x=at, line={"color": CURSOR, "dash": "dash", "width": 1})
    xaxis = {"title": "step t"}
    slider = len(t) > FIGURE_A1_WINDOW + 50
    if slider:
        xaxis.update(range=[0, FIGURE_A1_WINDOW], rangeslider={"visible": True, "thickness": 0.1})
    # the legend under the axis title, and that under the range slider (as in Figure A1)
    fig.update_layout(template="plotly_white", xaxis=xaxis, yaxis_title="reward",
                      margin={"t": 80, "b": 150 if slider else 80},
                      title=dict(text=f"r~ with {what}<br><sup>sum r~ {np.sum(edited):.1f} vs {np.sum(original):.1f} "
                                      f"as learned ({np.sum(edited) - np.sum(original):+.1f})</sup>",
                                 font=dict(size=15)),
                      legend={"orientation": "h", "x": 0, "y": -0.45 if slider else -0.18, "yanchor": "top"},
                      height=540 if slider else 480)
    return fig
