"""Graph: the time-unrolled DAG of the chosen checkpoint, its summary graph and its edges."""

import io

import common
import pandas as pd
import streamlit as st

from grd_viz.learn.edges import evidence_note
from grd_viz.model.causal import MASK_NAMES
from grd_viz.view.figures.dag import dag_figure
from grd_viz.view.figures.masks import evidence_history_figure
from grd_viz.view.figures.summary import summary_figure
from grd_viz.view.graph import (
    MAX_DRAWN_EDGES,
    MaskSet,
    reward_graph,
    reward_summary,
    summary_graph,
    to_json,
    unrolled_graph,
    write_graphml,
)

st.title("Learned causal graph")
ckpt = common.require_checkpoint()
if ckpt is None:
    st.stop()
if ckpt.masks is None:
    st.info(f"Method '{ckpt.method}' learns no causal masks: there is no graph to draw for this checkpoint. "
            "Its rewards are on the Rewards page.")
    st.stop()

c1, c2 = st.columns(2)  # two a row: four cut their labels on a narrow page
c3, c4 = st.columns(2)
k = c1.slider("Time slices K", 1, 5, 2, key="graph_k")
greedy = c2.checkbox("Draw the greedy mask", value=True, key="graph_greedy",
                     help="off: draw every edge with P(edge) at or above the threshold")
threshold = None if greedy else c2.slider("P(edge) threshold", 0.0, 1.0, 0.5, 0.01, key="graph_threshold")
hide = c3.checkbox("Hide unused dims", value=ckpt.env.obs_dim > 12, key="graph_hide")
masks = c4.multiselect("Masks", list(MASK_NAMES), default=list(MASK_NAMES), key="graph_masks",
                       help="s2r / a2r: into the reward; s2s / a2s: into the next state")
view = st.radio("Show", ["the reward and its ancestors", "the full graph"], horizontal=True, key="graph_view",
                help="the reward view draws the edges into r and the dynamics edges that lead to a reward parent, "
                     f"the strongest first, at most {MAX_DRAWN_EDGES}")
ms = MaskSet.from_checkpoint(ckpt)
if view == "the full graph" or set(masks or []) != set(MASK_NAMES):
    g = unrolled_graph(ms, k, threshold, hide, False, masks or [])
else:
    g = reward_graph(ms, k, threshold)
title = f"{ckpt.env.id} · {ckpt.method} · step {ckpt.step}"
fig = dag_figure(g, title=title)
st.plotly_chart(fig, key="dag", config={"displaylogo": False})
st.caption(f"{g.number_of_nodes()} nodes, {g.number_of_edges()} edges drawn"
           + (f"; {g.graph['dropped']} weaker dynamics edges left out" if g.graph.get("dropped") else ""))

edges = [{"from": g.nodes[u]["label"], "t": g.nodes[u]["slice"], "to": g.nodes[v]["label"], "t'": g.nodes[v]["slice"],
          "mask": d["mask"], "evidence": d.get("evidence", ""), "P(edge)": round(d["prob"], 4),
          "greedy mask": "kept" if d["kept"] else "dropped"} for u, v, d in g.edges(data=True)]
sg = (summary_graph(ms, threshold, hide, masks or []) if view == "the full graph" or set(masks or []) != set(MASK_NAMES)
      else reward_summary(ms, threshold))
summary = [{"from": sg.nodes[u]["label"], "to": sg.nodes[v]["label"], "mask": d["mask"],
            "lagged": bool(d["lag"]), "P(edge)": round(d["prob"], 4)} for u, v, d in sg.edges(data=True)]
t1, t2 = st.tabs(["Edges (unrolled)", "Summary graph (one node per variable)"])
t1.dataframe(pd.DataFrame(edges), hide_index=True, width="stretch", key="edge_table")
if sg.number_of_edges():
    t2.plotly_chart(summary_figure(sg, title=title), key="summary_graph", config={"displaylogo": False})
t2.dataframe(pd.DataFrame(summary), hide_index=True, width="stretch", key="summary_table")


st.subheader("The evidence of the reward edges")
ev = ckpt.evidence
if ev is None:
    st.info("This checkpoint stores no evidence of its reward edges: `grd-viz evidence RUN` takes it on the run's "
            "buffer (`--save` stores it), and a run takes it at every evaluation. P(edge) above is a training "
            "quantity, not a confidence.")
else:
    if not ev.calibrated:
        st.warning("The evidence is **not calibrated** on this run: its structured placebos (an echo, a lead, a slow "
                   "copy of its own inputs) pass p < 0.05 too often, so its confirmed edges may hold non-parents.")
    st.markdown(evidence_note(ev, legend=True))
    rows = [{"edge": f"{e.label} → r", "evidence": e.state, "effect": e.evidence.effect, "95% low": e.evidence.low,
             "95% high": e.evidence.high, "p": e.evidence.p,
             "group": f"{e.evidence.group} ({e.evidence.group_state})" if e.evidence.group else "",
             "learned mask": "kept" if e.kept else "dropped", "P(edge)": round(e.p_edge, 3)}
            for e in ckpt.reward_edges()]
    st.dataframe(pd.DataFrame(rows), hide_index=True, width="stretch", key="evidence_table", column_config={
        "effect": st.column_config.NumberColumn(format="%.2e", help="the share of the returns' variance the edge's own "
                                                "variation explains"),
        "95% low": st.column_config.NumberColumn(format="%.2e"),
        "95% high": st.column_config.NumberColumn(format="%.2e"),
        "p": st.column_config.NumberColumn(format="%.2g", help="of the edge's test against all the other inputs")})
    for line in ev.group_lines():
        st.caption(line)
if ckpt.history.evidence:
    st.plotly_chart(evidence_history_figure(ckpt.history, ckpt.obs_labels, ckpt.act_labels), key="evidence_history",
                    config={"displaylogo": False})


def graphml_bytes() -> bytes:
    buf = io.BytesIO()
    write_graphml(g, buf)  # the same file as grd-viz graph -o graph.graphml
    return buf.getvalue()


d1, d2, d3, d4 = st.columns(4)
# plotly.js inlined: the file opens offline, as grd-viz graph -o graph.html writes it
d1.download_button("Download HTML", fig.to_html(include_plotlyjs=True), file_name="graph.html", mime="text/html",
                   key="dl_html")
d2.download_button("Download GraphML", graphml_bytes(), file_name="graph.graphml", mime="application/xml",
                   key="dl_graphml")
d3.download_button("Download JSON", to_json(g), file_name="graph.json", mime="application/json", key="dl_json")


@st.cache_data(show_spinner="Writing the report (one episode rolled out)...", max_entries=8)
def _report(path: str, modified: float) -> str:
    from grd_viz.view.report import build_report

    return build_report(common.checkpoint(path))


if d4.button("Build the report", key="build_report", help="one offline HTML file: the graph, Figure A1, the masks, "
             "the training curves, the evidence and the config (what grd-viz report writes)"):
    st.session_state["report_of"] = str(ckpt.path)
if st.session_state.get("report_of") == str(ckpt.path):
    d4.download_button("Download the report", _report(str(ckpt.path), common.mtime(ckpt.path)),
                       file_name=f"{ckpt.path.parent.name}-report.html", mime="text/html", key="dl_report")
