"""Masks: the four heatmaps, edge probabilities over training, and the graph as it was then."""

import common
import streamlit as st

from grd_viz.view.figures.dag import dag_figure
from grd_viz.view.figures.masks import evolution_figure, evolution_heatmap, mask_heatmaps
from grd_viz.view.graph import MaskSet, reward_graph, unrolled_graph

st.title("Masks")
ckpt = common.require_checkpoint()
if ckpt is None:
    st.stop()
if ckpt.masks is None:
    st.info(f"Method '{ckpt.method}' learns no causal masks: nothing to show here.")
    st.stop()

ms = MaskSet.from_checkpoint(ckpt)
st.plotly_chart(mask_heatmaps(ms, title=f"P(edge) of every mask at step {ckpt.step} (● kept by the greedy mask)"),
                key="heatmaps")

h = ckpt.history
steps = [int(s) for s in h.step.tolist()]
st.subheader("Over training")
if not steps or not h.probs:
    st.info("This checkpoint holds no evaluation history yet.")
    st.stop()
c1, c2 = st.columns([1, 1])
mask = c1.radio("Reward parents of", ["s2r", "a2r"], horizontal=True, key="evo_mask",
                format_func=lambda m: "states (s2r)" if m == "s2r" else "actions (a2r)")
style = c2.radio("Draw as", ["heatmap", "lines"], horizontal=True, key="evo_style")  # 17 lines do not read
fig = (evolution_figure if style == "lines" else evolution_heatmap)(h, ckpt.obs_labels, ckpt.act_labels, mask)
st.plotly_chart(fig, key="evolution")

st.subheader("The graph as it was")
if len(steps) > 1:
    at = st.select_slider("Training step", options=steps, value=steps[-1], key="history_step")
else:
    at = steps[0]
    st.caption(f"One evaluation so far (step {at}).")
whole = st.toggle("Every edge (else the reward and its ancestors)", value=False, key="history_full")
then = MaskSet.from_checkpoint(ckpt, history_index=steps.index(at))
g = unrolled_graph(then, 2, None, ckpt.env.obs_dim > 12) if whole else reward_graph(then, 2)
st.plotly_chart(dag_figure(g, title=f"greedy graph at step {at}"), key="dag_then")
st.caption(f"{g.number_of_edges()} edges drawn at step {at}"
           + (f"; {g.graph['dropped']} weaker dynamics edges left out" if g.graph.get("dropped") else ""))
