"""Training: the curves of one or more runs from their metrics.jsonl, refreshed while they are
written (grd_viz.view.curves draws them; each chart's data downloads as CSV)."""

from pathlib import Path

import common
import streamlit as st

from grd_viz.view import catalog
from grd_viz.view.curves import (
    CHARTS,
    chart_csv,
    chart_figure,
    chart_series,
    has_wall_time,
)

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
weight = st.slider("Smoothing", 0.0, 0.99, 0.6, 0.01, key="tr_smooth",
                   help="exponential moving average of the per-interval training series, as TensorBoard; "
                        "evaluations and episodes are drawn as measured")
c2, c3, c4 = st.columns(3)  # the toggles a row of their own, so their labels show whole
log_ok = c2.toggle("Log scale", value=True, key="tr_log", help="a log y axis where a series spans a decade or more")
wall = c3.toggle("Hours", value=False, key="tr_wall", help="x axis: wall-clock hours since each run's first record")
live = c4.toggle("Live", value=True, key="tr_live", help="read the runs' metrics again every 5 s")


def charts() -> None:
    data = {}
    for run in picked:
        mf = catalog.metrics_file(run)
        if mf.skipped:
            st.warning(f"{mf.skipped} line(s) of {common.relative(run, root)}/metrics.jsonl are not readable records "
                       "and were skipped.")
        data[common.relative(run, root)] = mf.records
    total = sum(len(r) for r in data.values())
    last = max((r["step"] for recs in data.values() for r in recs), default=0)
    x = "step"
    if wall and has_wall_time(data):
        x = "wall"
    elif wall:
        st.caption("These runs' metrics carry no wall-clock times (written by an older grd-viz): drawn by step.")
    st.caption(f"{total} records, last at step {last}")
    cols = st.columns(2)
    drawn = 0
    for chart in CHARTS:
        found = chart_series(chart, data)
        fig = chart_figure(chart, found, weight, log_ok, x, several_runs=len(data) > 1)
        if fig is None:
            continue
        with cols[drawn % 2]:
            st.plotly_chart(fig, key=f"tr_{drawn}")
            st.download_button("CSV", chart_csv(found), file_name=f"{chart.title.split(':')[0].replace(' ', '_')}.csv",
                               mime="text/csv", key=f"tr_csv_{drawn}", icon=":material/download:")
        drawn += 1


if live:
    st.fragment(charts, run_every="5s")()
else:
    charts()
