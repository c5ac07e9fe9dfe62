"""Dynamics: what the learned dynamics model predicts of the next state, and where it drifts when
it imagines on its own."""

import common
import numpy as np
import streamlit as st

from grd_viz.view.beliefs import BAND
from grd_viz.view.figures.dynamics import dynamics_figure, imagined_figure
from grd_viz.view.rollout import reward_parents

st.title("Dynamics: predicted vs actual next state")
ckpt, model = common.require_model()
st.caption("phi_dyn, the mixture-density network GRD learns beside the reward model, predicts each state dim "
           "j at the next step from its parents in the learned graph. The state->state mask, and with it the compact "
           "state the policy sees, rests on these predictions.")
seed, length = common.episode_inputs(ckpt, "dyn")
data = common.episode(ckpt, seed, length)
labels = ckpt.obs_labels
pred, rows = common.beliefs(ckpt, seed, length)

m1, m2 = st.columns(2)
m1.metric("inside the band", f"{100 * np.mean([r['inside_band'] for r in rows]):.1f}%",
          help=f"the share of actual next states inside phi_dyn's mean ± {BAND:g} std")
m2.metric("mean NLL per dim", f"{np.mean([r['nll'] for r in rows]):.3f}")
worst = max(rows, key=lambda r: r["nll"])
st.markdown(f"Worst-fitted dim: **{worst['dim']}** (NLL {worst['nll']:.3f})")

s_par, _ = reward_parents(ckpt)
default = s_par[:4] or list(range(min(4, len(labels))))
dims = st.multiselect("State dims to draw", list(range(len(labels))), default=default, format_func=lambda j: labels[j],
                      key="dyn_dims", help="the reward parents first")
c1, c2 = st.columns(2)
horizon = int(c1.slider("Imagine H steps ahead from every H-th real state (0: off)", 0, 100, 25, key="dyn_h"))
if dims:
    imagined = common.imagined(ckpt, seed, length, horizon) if horizon else None
    st.plotly_chart(dynamics_figure(data, pred, labels, dims, imagined, horizon,
                                    title=f"{ckpt.env.id} · {ckpt.method} · step {ckpt.step} · seed {seed}"),
                    key="dyn_fig")
st.subheader("Fit per state dim over the episode")
st.dataframe([{"state dim": r["dim"], "reward parent": "yes" if j in s_par else "",
               "NLL": round(r["nll"], 3), "RMSE": float(f"{r['rmse']:.4g}"), "MAE": float(f"{r['mae']:.4g}"),
               "actual std": float(f"{r['actual_std']:.4g}"),
               f"inside ± {BAND:g} std": f"{100 * r['inside_band']:.1f}%"}
              for j, r in enumerate(rows)], hide_index=True, key="dyn_table", height=35 * (len(rows) + 1) + 3)

st.subheader("An imagined rollout against the real one")
st.caption("From a real state, the policy acts on the states the dynamics model imagines (its mixture mean), "
           "H steps on; the reward model scores both.")
c1, c2 = st.columns(2)
last = max(len(data.obs) - 1, 0)
start = int(c1.slider("Start step", 0, last, min(50, last), key="dyn_start"))
h = int(c2.slider("Horizon H", 1, 200, 30, key="dyn_ih"))
im, real_r = common.imagined_rollout(ckpt, seed, length, start, h)
shown = dims or default
st.plotly_chart(imagined_figure(data, im, real_r, labels, shown,
                                title=f"{h} imagined steps from the real state at step {start}"), key="dyn_imagined")
n = min(h, len(data.obs) - start)
st.caption(f"Over the {n} steps both cover: sum r~ on the imagined states {im.reward[:n].sum():.2f}, "
           f"on the real ones {real_r[start:start + n].sum():.2f}, "
           f"grounded {data.grounded[start:start + n].sum():.2f}.")
