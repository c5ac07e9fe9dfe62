"""Training: the learning curves of a run from its metrics.jsonl, refreshed while it is written."""

from pathlib import Path

import common
import plotly.graph_objects as go
import streamlit as st

from grd_viz.store import catalog

st.title("Training curves")
root = common.folder()
runs = catalog.find_runs(root)
if not runs:
    st.info(f"No run folders (with a metrics.jsonl) under {root}.")
    st.stop()
chosen = common.chosen()
default = Path(chosen).parent if chosen else runs[0]
options = [str(r) for r in runs]
run = st.selectbox("Run", options, index=options.index(str(default)) if str(default) in options else 0, key="tr_run")
live = st.toggle("Refresh every 5 s", value=True, key="tr_live")


def curves() -> None:
    mf = catalog.metrics_file(run)
    recs = mf.records
    if mf.skipped:
        st.warning(f"{mf.skipped} line(s) of {run}/metrics.jsonl are not readable records and were skipped.")
    ev = [r for r in recs if r.get("kind") == "eval"]
    ep = [r for r in recs if r.get("kind") == "episode"]
    tr = [r for r in recs if r.get("kind") == "train"]
    last = max((r.get("step", 0) for r in recs), default=0)
    st.caption(f"{len(recs)} records, last at step {last}")
    fig = go.Figure()
    fig.add_trace(go.Scatter(x=[r["step"] for r in ep], y=[r.get("return") for r in ep], mode="markers",
                             name="delayed return (collected episodes)", marker={"size": 4, "opacity": 0.5}))
    fig.add_trace(go.Scatter(x=[r["step"] for r in ev], y=[r.get("eval_return") for r in ev], mode="lines+markers",
                             name="eval return"))
    fig.update_layout(title="Returns", xaxis_title="environment step", height=350)
    st.plotly_chart(fig, key="tr_returns")
    c1, c2 = st.columns(2)
    fig = go.Figure(go.Scatter(x=[r["step"] for r in ev], y=[r.get("reward_corr") for r in ev], mode="lines+markers"))
    fig.update_layout(title="corr(r~, r) at each evaluation", yaxis_range=[-1, 1], height=300)
    c1.plotly_chart(fig, key="tr_corr")
    keys = sorted({k for r in tr for k in r if k.startswith("loss/") and not k.startswith("loss/sp_")})
    fig = go.Figure([go.Scatter(x=[r["step"] for r in tr if k in r], y=[r[k] for r in tr if k in r], name=k)
                     for k in keys])
    fig.update_layout(title="Losses", height=300, yaxis_type="log" if all(
        (r.get(k) or 1) > 0 for r in tr for k in keys) else "linear")
    c2.plotly_chart(fig, key="tr_losses")


if live:
    st.fragment(curves, run_every="5s")()
else:
    curves()
