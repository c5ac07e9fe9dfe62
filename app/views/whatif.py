"""What if: interventions on the learned model. Hold an input at another value, cut a kept edge or
add a dropped one, and see r~ and the predicted next state change."""

import common
import numpy as np
import streamlit as st

from grd_viz.model.causal import MASK_NAMES, kept
from grd_viz.view.beliefs import Edge, Edits, Setting
from grd_viz.view.figures.rewards import intervention_figure

st.title("What if: interventions on the learned model")
ckpt, model = common.require_model()
seed, length = common.episode_inputs(ckpt, "wi")
data = common.episode(ckpt, seed, length)
o, a = ckpt.obs_labels, ckpt.act_labels


def edges(keep: bool) -> list[Edge]:
    out = []
    for name in MASK_NAMES:
        for idx in zip(*np.nonzero(kept(ckpt.masks["greedy"][name]) == keep)):
            out.append(Edge(name, int(idx[0]), int(idx[1]) if len(idx) > 1 else None))
    return out


def edge_label(e: Edge) -> str:
    return e.label(o, a).replace("->", " → ").replace(":", ": ", 1)


st.caption("The model's inputs are the state and action of each step; its graph is the greedy masks. A cut edge "
           "is a mask entry set to 0 (for the reward model exactly the input zeroed through the mask), an added "
           "one set to 1. Nothing is retrained: this asks what the model as learned would say.")
c1, c2 = st.columns(2)
cut = c1.multiselect("Cut kept edges", edges(True), format_func=edge_label, key="wi_cut", select_all=False,
                     help="the reward's parents first, then the dynamics edges")
add = c2.multiselect("Add edges the model dropped", edges(False), format_func=edge_label, key="wi_add",
                     select_all=False)
last = max(len(data.obs) - 1, 0)
t = int(st.slider("Step t", 0, last, min(50, last), key="wi_t"))
settings = []
if st.checkbox("Hold an input at another value", key="wi_hold"):
    inputs = [("state", j) for j in range(len(o))] + [("action", k) for k in range(len(a))]
    c1, c2, c3 = st.columns([2, 3, 1])
    kind, idx = c1.selectbox("Input", inputs, format_func=lambda x: (o if x[0] == "state" else a)[x[1]], key="wi_input")
    series = (data.obs if kind == "state" else data.action)[:, idx]
    lo, hi = float(series.min()), float(series.max())
    pad = 0.5 * (hi - lo) or 1.0
    value = c2.slider("Value", lo - pad, hi + pad, float(series[t]), key="wi_value",
                      help=f"over the episode this input ranged {lo:.3g} .. {hi:.3g}; at step t it was {series[t]:.3g}")
    every = c3.radio("Apply at", ["step t", "every step"], key="wi_every") == "every step"
    settings = [Setting(kind, idx, value)]
edits = Edits(cut=list(cut), add=list(add), settings=settings, at=None if (not settings or every) else t)
if edits:
    edited, what = model.edited(edits), edits.describe(o, a)
else:  # the model as learned, until an edit is chosen: the page shows what it would compare against
    st.info("No edit yet: below is the model as learned. Choose an edge to cut or add, or hold an input at a value, "
            "to see what it would say instead.")
    edited, what = model, "no edit"

r0, r1 = model.reward(data.obs, data.action), edited.reward(data.obs, data.action)
p0 = model.predict(data.obs[t:t + 1], data.action[t:t + 1], t0=t)
p1 = edited.predict(data.obs[t:t + 1], data.action[t:t + 1], t0=t)
m1, m2 = st.columns(2)  # two a row: three cut their labels and deltas on a narrow page
m1.metric(f"r~ at step {t}", f"{r1[t]:.4f}", f"{r1[t] - r0[t]:+.4f}",
          help=f"as learned: {r0[t]:.4f}; the change is the edit's")
m2.metric("sum of r~", f"{r1.sum():.2f}", f"{r1.sum() - r0.sum():+.2f}",
          help=f"over the episode; as learned: {r0.sum():.2f}; the grounded return is {data.grounded.sum():.2f}")
st.caption(f"As learned: r~ {r0[t]:.4f} at step {t}, sum {r0.sum():.2f}; the grounded return is "
           f"{data.grounded.sum():.2f}.")
st.plotly_chart(intervention_figure(data, r0, r1, what, at=t), key="wi_fig")
st.subheader(f"Predicted next state $s_{{t+1}}$ at step {t}")
changed = np.flatnonzero(~np.isclose(p0.mean[0], p1.mean[0], rtol=0, atol=1e-7))
rows = [{"state dim": o[j], "actual": float(data.next_obs[t, j]), "predicted as learned": float(p0.mean[0, j]),
         "predicted with the edit": float(p1.mean[0, j]), "change": float(p1.mean[0, j] - p0.mean[0, j]),
         "std as learned": float(p0.std[0, j]), "std with the edit": float(p1.std[0, j])} for j in range(len(o))]
only = st.checkbox(f"Only the dims the edit changes ({len(changed)} of {len(o)})", value=bool(len(changed)),
                   key="wi_only")
st.dataframe([rows[j] for j in changed] if only else rows, hide_index=True, key="wi_table")
flags = [f'--cut "{e.label(o, a)}"' for e in cut] + [f'--add "{e.label(o, a)}"' for e in add]
flags += [f'--set "{(o if s.kind == "state" else a)[s.index]}={s.value:.4g}"' for s in settings]
flags += [] if edits.at is None else [f"--at {edits.at}"]
st.caption("The same edit over a replay in Rerun:")
st.code(f"grd-viz replay {ckpt.path} --seed {seed} --max-steps {length} " + " ".join(flags), language="bash")
