"""Compare: two checkpoints of the same env side by side."""

import common
import pandas as pd
import plotly.graph_objects as go
import streamlit as st

from grd_viz.errors import GrdVizError
from grd_viz.view.figures import diff_figure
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

fig = go.Figure()
for name, ck in (("A", a), ("B", b)):
    h = ck.history
    fig.add_trace(go.Scatter(x=h.step.tolist(), y=h.eval_return.tolist(), mode="lines+markers",
                             name=f"{name}: {ck.method} seed {ck.config.seed}"))
fig.update_layout(title="Eval return over training", xaxis_title="environment step", yaxis_title="return", height=350)
st.plotly_chart(fig, key="cmp_curves")

cols = st.columns(2)
for col, name, ck in ((cols[0], "A", a), (cols[1], "B", b)):
    s, act = ck.reward_parents()
    col.markdown(f"**{name} reward parents** ({ck.method})")
    if ck.masks is None:
        col.caption("no masks (this method learns no causal structure)")
    else:
        col.write(", ".join(s + act) or "none")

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
