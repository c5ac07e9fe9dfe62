"""Training: the curves of one or more runs from their metrics.jsonl, refreshed while they are
written. TensorBoard's habits: one chart per scalar or group (an actor loss of -300 does not
flatten L_rew), log scale where the values span decades, smoothing, runs overlaid."""

from pathlib import Path

import common
import numpy as np
import plotly.graph_objects as go
import streamlit as st

from grd_viz.store import catalog

#: (title, keys of the train or eval records, log scale by default)
CHARTS = [
    ("Return: episodes collected (delayed) and evaluations", ("episode:return", "eval:eval_return"), False),
    ("corr(r~, r) at each evaluation", ("eval:reward_corr",), False),
    ("MSE of r~ at each evaluation", ("eval:reward_mse",), True),
    ("Eval return spread (std over episodes)", ("eval:eval_return_std",), False),
    ("L_rew", ("train:loss/rew",), True),
    ("L_dyn", ("train:loss/dyn",), False),
    ("L_sp and its groups", ("train:loss/sp", "train:loss/sp_s2r", "train:loss/sp_a2r", "train:loss/sp_s2s_offdiag",
                             "train:loss/sp_s2s_diag", "train:loss/sp_a2s"), True),
    ("Kept edges per mask", ("train:kept/s2r", "train:kept/a2r", "train:kept/s2s", "train:kept/a2s"), False),
    ("SAC critic loss", ("train:loss/critic",), True),
    ("SAC actor loss", ("train:loss/actor",), False),
    ("SAC temperature alpha", ("train:sac/alpha",), True),
    ("SAC policy entropy", ("train:sac/entropy",), False),
    ("SAC Q", ("train:sac/q",), False),
    ("Mean r~ of the SAC batch", ("train:reward/pred_mean",), False),
    ("Steps per second", ("train:sps",), False),
]
PALETTE = ["#4C78A8", "#E45756", "#54A24B", "#B279A2", "#F58518", "#72B7B2", "#9D755D", "#FF9DA6"]


def smooth(y: list, weight: float) -> list:
    """TensorBoard's smoothing: an exponential moving average, debiased at the start."""
    out, last, n = [], 0.0, 0
    for v in y:
        if v is None or not np.isfinite(v):
            out.append(None)
            continue
        n += 1
        last = weight * last + (1 - weight) * v
        out.append(last / (1 - weight ** n))
    return out


st.title("Training curves")
root = common.folder()
runs = catalog.find_runs(root)
if not runs:
    st.info(f"No run folders (with a metrics.jsonl) under {root}.")
    st.stop()
chosen = common.chosen()
default = Path(chosen).parent if chosen else runs[0]
options = [str(r) for r in runs]
picked = st.multiselect("Runs (overlaid)", options, default=[str(default)] if str(default) in options else options[:1],
                        format_func=lambda r: common.relative(r, root), key="tr_runs")
c1, c2, c3 = st.columns([2, 1, 1])
weight = c1.slider("Smoothing", 0.0, 0.99, 0.6, 0.01, key="tr_smooth", help="exponential moving average, as TensorBoard")
log_ok = c2.toggle("Log scale where it helps", value=True, key="tr_log")
live = c3.toggle("Refresh every 5 s", value=True, key="tr_live")


def charts() -> None:
    data = {}
    for run in picked:
        mf = catalog.metrics_file(run)
        if mf.skipped:
            st.warning(f"{mf.skipped} line(s) of {common.relative(run, root)}/metrics.jsonl are not readable records "
                       "and were skipped.")
        data[run] = mf.records
    total = sum(len(r) for r in data.values())
    last = max((r["step"] for recs in data.values() for r in recs), default=0)
    st.caption(f"{total} records, last at step {last}")
    cols = st.columns(2)
    drawn = 0
    for title, keys, log in CHARTS:
        fig = go.Figure()
        values = []
        for ri, (run, recs) in enumerate(data.items()):
            for ki, key in enumerate(keys):
                kind, name = key.split(":")
                rows = [r for r in recs if r["kind"] == kind and r.get(name) is not None]
                if not rows:
                    continue
                x, y = [r["step"] for r in rows], [r[name] for r in rows]
                values += y
                label = (common.relative(run, root) + " · " if len(data) > 1 else "") + name
                color = PALETTE[(ri * len(keys) + ki) % len(PALETTE)]
                if kind == "episode":  # raw points, as collected
                    fig.add_trace(go.Scatter(x=x, y=y, mode="markers", name=label, marker={"size": 3, "opacity": 0.35,
                                                                                           "color": color}))
                    continue
                if weight > 0 and len(y) > 2:  # the raw series faint, the smoothed one on top
                    fig.add_trace(go.Scatter(x=x, y=y, mode="lines", line={"color": color, "width": 1}, opacity=0.3,
                                             showlegend=False, hoverinfo="skip"))
                    y = smooth(y, weight)
                fig.add_trace(go.Scatter(x=x, y=y, mode="lines", name=label, line={"color": color}))
        if not fig.data:
            continue
        positive = all(v > 0 for v in values)
        fig.update_layout(title=title, height=300, margin={"t": 40, "b": 30},
                          yaxis_type="log" if log and log_ok and positive else "linear",
                          legend={"orientation": "h", "y": -0.25}, xaxis_title="environment step")
        cols[drawn % 2].plotly_chart(fig, key=f"tr_{drawn}")
        drawn += 1


if live:
    st.fragment(charts, run_every="5s")()
else:
    charts()
