"""Compare: two checkpoints of the same env side by side."""

import common
import pandas as pd
import plotly.graph_objects as go
import streamlit as st

from grd_viz.errors import GrdVizError
from grd_viz.view.figures.masks import diff_figure
from grd_viz.view.graph import MaskSet, graph_diff

st.title("Compare two checkpoints")
root = common.folder()
try:
    good = common.readable(root)
except GrdVizError as e:
    st.warning(str(e))
    st.stop()
if len(good) < 2:
    st.info("Comparing needs two readable checkpoints in this folder.")
    st.stop()
by_path = {r["path"]: r for r in good}
paths = list(by_path)
first = common.chosen() if common.chosen() in by_path else paths[0]
c1, c2 = st.columns(2)
a_path = c1.selectbox("A", paths, index=paths.index(first), key="cmp_a", format_func=lambda p: common.label(by_path[p]))
same_env = [p for p in paths if by_path[p]["env"] == by_path[a_path]["env"] and p != a_path]
if not same_env:
    st.info(f"No other checkpoint of {by_path[a_path]['env']} in this folder to compare with.")
    st.stop()
b_path = c2.selectbox("B (same env)", same_env, key="cmp_b", format_func=lambda p: common.label(by_path[p]))
a, b = common.checkpoint(a_path), common.checkpoint(b_path)

COLORS = {"A": "#E45756", "B": "#4C78A8"}  # two runs that never look alike
DASH = {"A": "solid", "B": "dash"}
rows = []
c1, c2 = st.columns(2)
for col, key, title, axis in ((c1, "eval_return", "Eval return", "return"),
                              (c2, "reward_corr", "corr(r~, r) at each evaluation", "corr(r~, r)")):
    fig = go.Figure()
    for name, ck in (("A", a), ("B", b)):
        h = ck.history
        y = getattr(h, key).tolist()
        fig.add_trace(go.Scatter(x=h.step.tolist(), y=y, mode="lines+markers",
                                 name=f"{name}: {ck.method} s{ck.config.seed}",
                                 line={"color": COLORS[name], "dash": DASH[name]}, marker={"size": 6}))
        rows += [{"run": name, "checkpoint": str(ck.path), "series": key, "step": int(st_), "value": v}
                 for st_, v in zip(h.step.tolist(), y)]
    fig.update_layout(title=dict(text=title, font=dict(size=15)), xaxis_title="environment step", yaxis_title=axis,
                      height=340, legend={"orientation": "h", "y": -0.28, "x": 0}, margin={"t": 44})
    col.plotly_chart(fig, key=f"cmp_{key}")
st.download_button("CSV", pd.DataFrame(rows).to_csv(index=False), file_name="compare.csv", mime="text/csv",
                   key="cmp_csv", icon=":material/download:")

st.subheader("Reward parents")
parents = []
for name, ck in (("A", a), ("B", b)):
    if ck.masks is None:
        continue
    parents.append({"run": f"{name}: {ck.method} s{ck.config.seed}",
                    **{f"{e.label} → r": ("kept" if e.kept else "·") + (f" ({e.state})" if e.state else "")
                       for e in ck.reward_edges()}})
if parents:
    st.dataframe(pd.DataFrame(parents).set_index("run").T, width="stretch", key="cmp_parents")
    st.caption("kept: the learned mask keeps the edge; in brackets its evidence, where the checkpoint has one.")
else:
    st.caption("Neither method learns a causal structure.")

if a.masks is None or b.masks is None:
    st.info("The graph diff needs two checkpoints with causal masks.")
    st.stop()
diff = graph_diff(MaskSet.from_checkpoint(a), MaskSet.from_checkpoint(b))
st.subheader(f"Graph diff: {len(diff['gained'])} edges gained, {len(diff['lost'])} lost (B relative to A)")
st.plotly_chart(diff_figure(diff), key="cmp_diff")
t1, t2 = st.tabs(["Gained", "Lost"])
cols_ = ["mask", "source", "target", "prob_a", "prob_b"]
t1.dataframe(pd.DataFrame(diff["gained"], columns=cols_), hide_index=True, width="stretch", key="cmp_gained")
t2.dataframe(pd.DataFrame(diff["lost"], columns=cols_), hide_index=True, width="stretch", key="cmp_lost")
