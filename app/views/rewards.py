"""Rewards: Figure A1 for a fresh rollout of the chosen policy, and what drove it."""

from pathlib import Path

import common
import numpy as np
import plotly.graph_objects as go
import streamlit as st
from plotly.subplots import make_subplots

from grd_viz.envs.labels import by_quantity
from grd_viz.errors import GrdVizError
from grd_viz.learn.redistribution import has_reward_model
from grd_viz.view.figures.rewards import FIGURE_A1_WINDOW, figure_a1, figure_a1_csv
from grd_viz.view.rollout import (
    comparable,
    frame_at,
    pearson,
    reward_parents,
    rewards_of,
)

st.title("Rewards: redistributed vs grounded (Figure A1)")
ckpt = common.require_checkpoint()
if ckpt is None:
    st.stop()
problem = common.env_problem(ckpt)
if problem:
    st.warning(f"Rollouts are disabled for this checkpoint: {problem}. Its graph and masks still show on "
               "the Graph and Masks pages.")
    st.stop()


seed, length = common.episode_inputs(ckpt, "rw")
data = common.episode(ckpt, seed, length)


def scorers() -> dict[str, tuple[str, str]]:
    """Other checkpoints in the folder whose reward model can score this episode:
    path -> (label for the picker, the run folder's name for the legend)."""
    out = {}
    for row in common.readable(common.folder()):
        if row["path"] == str(ckpt.path):
            continue
        try:
            other = common.checkpoint(row["path"])
        except GrdVizError:
            continue
        if comparable(ckpt, other) and has_reward_model(other.method):
            out[row["path"]] = (common.label(row), Path(row["path"]).parent.name)
    return out


@st.cache_data(show_spinner="Scoring the episode...", max_entries=64)
def scored(path: str, modified: float, episode_key: tuple, _data) -> dict[str, list[float]]:
    """The checkpoint at ``path`` scoring the episode ``_data`` (cached by ``episode_key``, which
    names that episode; Streamlit does not hash the underscored argument)."""
    return {k: v.tolist() for k, v in rewards_of([common.checkpoint(path)], _data).items()}


options = scorers()
picked = st.multiselect("Also draw the redistributed reward of (the same episode, scored by another "
                        "checkpoint's reward model)", list(options), format_func=lambda p: options[p][0],
                        key="rw_compare")
others = {}
for p in picked:
    for name, r in scored(p, common.mtime(p), (str(ckpt.path), common.mtime(ckpt.path), seed, length), data).items():
        others[f"{name}: {options[p][1]}"] = r
s = data.summary
m1, m2 = st.columns(2)  # two a row: the values stay whole in a narrow window
m1.metric("Return (grounded)", f"{s.grounded_return:.1f}")
if data.redistributed is None:
    st.info(f"Method '{ckpt.method}' has no per-step reward model: only the grounded reward is drawn.")
else:
    m3, m4 = st.columns(2)
    m2.metric("Sum of r~", f"{s.redistributed_return:.1f}")
    m3.metric("corr(r~, r)", f"{s.corr:.3f}")
    m4.metric("MSE", f"{s.mse:.4g}")
mark = None
if st.toggle("Show the rendered frame at a step (marked on the plot)", key="rw_frame"):
    c1, c2 = st.columns([1, 2])
    mark = int(c2.slider("Step", 0, len(data.grounded) - 1, 0, key="rw_frame_t"))
    try:
        c1.image(frame_at(ckpt, seed, mark), caption=f"step {mark}: r {data.grounded[mark]:.3f}"
                 + ("" if data.redistributed is None else f", r~ {data.redistributed[mark]:.3f}"))
    except Exception as e:  # no renderer here: say so, keep the page
        c1.warning(f"No frame: {e}")
st.plotly_chart(figure_a1(data, title=f"{ckpt.env.id} · {ckpt.method} · step {ckpt.step}", others=others, mark=mark),
                key="figure_a1")
st.download_button("CSV", figure_a1_csv(data, others), file_name="figure_a1.csv", mime="text/csv", key="rw_csv",
                   icon=":material/download:")
if others:
    st.dataframe([{"reward model": name, "sum of r~": float(np.sum(r)),
                   "corr(r~, r)": pearson(np.array(r), data.grounded)}
                  for name, r in others.items()], hide_index=True, key="rw_compare_table")

s_par, _ = reward_parents(ckpt)
st.subheader("Reward parents over the episode")
groups = by_quantity(ckpt.obs_labels, s_par)  # one plot per physical quantity: angles are not flat lines
if groups:
    fig = make_subplots(rows=len(groups), cols=1, shared_xaxes=True, vertical_spacing=0.08,
                        subplot_titles=list(groups))
    for row, idx in enumerate(groups.values(), start=1):
        for i in idx:
            fig.add_trace(go.Scatter(x=np.arange(len(data.obs)), y=data.obs[:, i], name=ckpt.obs_labels[i],
                                     mode="lines", legendgroup=str(row)), row=row, col=1)
    fig.update_layout(height=200 + 220 * len(groups), legend={"tracegroupgap": 40})
    fig.update_xaxes(title_text="step t", row=len(groups), col=1)
    if len(data.obs) > FIGURE_A1_WINDOW + 50:  # the same readable window as Figure A1 above
        fig.update_xaxes(range=[0, FIGURE_A1_WINDOW])
        fig.update_layout(title=f"steps 0-{FIGURE_A1_WINDOW} of {len(data.obs)}: zoom out or pan to see the rest")
    st.plotly_chart(fig, key="parents")
else:
    st.caption("No state dim is a reward parent.")

st.subheader("Replay in Rerun")
st.code(f"grd-viz replay {ckpt.path} --seed {seed} --max-steps {length} --save replay.rrd && rerun replay.rrd",
        language="bash")
