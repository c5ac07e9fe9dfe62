"""Sweep: a grd-viz sweep's trials compared: learning curves as mean ± std over seeds, the final
returns, and how stable the learned reward graph is across seeds."""

import math

import common
import streamlit as st

from grd_viz.errors import GrdVizError
from grd_viz.sweep import results
from grd_viz.view.figures.sweeps import agreement_figure, sweep_curves_figure

st.title("Sweep: methods across seeds")
root = common.folder()
sweeps = results.find_sweeps(root) if root.is_dir() else []
if not sweeps:
    st.info(f"No sweep under {root}: run one with `grd-viz sweep --envs ... --methods ... --seeds ... --out FOLDER`, "
            "then open that folder (or one above it) here.")
    st.stop()
chosen = st.selectbox("Sweep", sweeps, format_func=lambda p: common.relative(p, root) if p != root else p.name,
                      key="sw_folder")
try:
    res = results.load(chosen, load_ckpt=common.checkpoint)
except GrdVizError as e:
    st.error(str(e))
    st.stop()
table = results.final_table(res)
done = sum(t.finished for t in res.trials)
st.caption(f"{len(res.trials)} trials in {len(res.groups())} groups (env, method, grid point), {done} finished. "
           "A group's seeds share everything but the seed.")
env = st.radio("Env", res.envs, horizontal=True, key="sw_env") if len(res.envs) > 1 else res.envs[0]
groups = res.groups(env)
st.plotly_chart(sweep_curves_figure({ts[0].label: results.curves(ts) for ts in groups.values()},
                                    title=f"{env}: eval return over training"), key="sw_curves")
st.subheader("Final eval return")
st.dataframe([{"group": r["label"],
               "final return (mean ± std)": "-" if math.isnan(r["mean"]) else f"{r['mean']:.1f} ± {r['std']:.1f}",
               "seeds finished": f"{r['finished']} of {r['seeds']}", "corr(r~, r)": None if math.isnan(r["corr"])
               else round(r["corr"], 3), "furthest eval step": r["at_step"]}
              for r in table if r["env"] == env], hide_index=True, key="sw_table")
st.subheader("Reward parents: how often each edge is kept across seeds")
names, labels, frac, counts = results.edge_agreement(res, env)
if len(names):
    st.caption("Each cell: the share of a group's seeds whose learned graph (greedy mask at its checkpoint) keeps "
               "that state dim or action as a parent of the reward. 0% or 100% everywhere is a stable graph.")
    st.plotly_chart(agreement_figure(names, labels, frac, counts, title=f"{env}: reward-parent agreement"),
                    key="sw_agree")
    names, labels, frac, counts = results.edge_agreement(res, env, by="evidence")
    if len(names):
        st.caption("The same for the evidence: the share of a group's seeds whose evidence (taken on its buffer's "
                   "episodes or on episodes of its policy, stored in its checkpoint) confirms the edge. Where the "
                   "masks disagree across seeds and the evidence does not, the data decided what L_sp left open.")
        st.plotly_chart(agreement_figure(names, labels, frac, counts, title=f"{env}: confirmed by the evidence",
                                         what="confirmed"),
                        key="sw_agree_evidence")
else:
    st.caption("No trial of this env has learned masks yet (GRD writes them with its first checkpoint).")
problems = [t for t in res.trials if t.problem and t.problem != "no checkpoint yet"]
if problems:
    st.warning("Unreadable checkpoints: " + "; ".join(f"{t.name}: {t.problem}" for t in problems))
