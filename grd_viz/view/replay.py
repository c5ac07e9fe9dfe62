"""``grd-viz replay``: a trained policy rolled out, every step streamed to Rerun beside the
offscreen-rendered MuJoCo frame: the paper's Figure A1, alive.

Timelines: ``step`` (global over the replay, so episodes never overwrite each other) and
``episode_step``. Entities (``<k>`` = episode index):

``camera``                              the rendered frame, JPEG
``reward/ep<k>/grounded``               the env's dense reward r_t
``reward/ep<k>/redistributed``          phi_rew(greedy masks) r~_t (and ``redistributed_<name>``
                                        for each ``--compare`` checkpoint with a reward model)
``return/ep<k>/{grounded,redistributed}``  their running sums; ``return/ep<k>/delayed`` the
                                        delayed return R at the episode's last step
``parents/<quantity>/ep<k>``            the reward-parent state dims, one labelled series each, one
                                        entity (and plot) per physical quantity (angles, velocities, ...)
``action/ep<k>``                        the actions, one labelled series each
``contribution/ep<k>``                  gradient x input of r~ per reward parent (state dims, then
                                        actions), one labelled series each
``dynamics/<dim>/ep<k>``                with ``--dynamics``: phi_dyn's one-step prediction of each state dim: the actual s_{t+1},
                                        the mixture mean, mean -+ 2 std, and the state imagined
                                        ``--imagine H`` steps ahead from each real s_{kH} (GRD only)
``dynamics/summary``                    per dim: NLL, RMSE, the share of s_{t+1} inside the band
``reward/ep<k>/edited``, ``return/ep<k>/edited``  with ``--cut`` / ``--add`` / ``--set``: r~ of
                                        the edited model, and ``edited`` in each dynamics entity
``imagination/reward/ep<k>``            with ``--dynamics``: r~ on the real states and on the imagined ones
``summary``                             per-episode return, sum r~, corr, mse (timeline ``episode``)
``graph``, ``graph_view``               the learned causal graph (static): its structure (GraphNodes /
                                        GraphEdges) and its drawing (Points2D, Arrows2D by P(edge)), the
                                        reward and its ancestors as ``grd-viz graph`` draws them
``scene/...``                           with ``--scene3d``: geoms once, body poses per step

Scalars are sent in columns every ``CHUNK`` steps (cheap); frames are logged as they render.
A group of series (parents, actions, contributions) is one entity with a scalar batch per row:
with one entity per series, every flush would write one Rerun chunk per series, each with its own
overhead (``bench/replay.py`` measures the file).
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from grd_viz.envs.labels import by_quantity
from grd_viz.errors import GrdVizError
from grd_viz.learn.runstate import Checkpoint, load_checkpoint
from grd_viz.process import check_interrupt
from grd_viz.view import entities as E
from grd_viz.view import (
    rerun_io,  # sets Rerun's log level before rerun itself is imported  # noqa: I001
)
from grd_viz.view.beliefs import LearnedModel, dynamics_summary, imagine
from grd_viz.view.replay_options import ReplayOptions
from grd_viz.view.rollout import (
    EpisodeSummary,
    attributions,
    check_comparable,
    close_env,
    open_env,
    reward_parents,
    single_thread,
    steps,
    summarize,
)

CHUNK = 50
__all__ = ["CHUNK", "ReplayOptions", "blueprint", "encode_jpeg", "open_replay_env", "replay"]


def encode_jpeg(frame: np.ndarray, quality: int) -> bytes:
    """Baseline JPEG with optimised Huffman tables (smaller than without, the same pixels)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(frame)).save(buf, format="JPEG", quality=quality, optimize=True)
    return buf.getvalue()


DYNAMICS_PER_TAB = 6  # state dims per dynamics tab: six plots of an episode stay readable


def blueprint(ckpt: Checkpoint, opts: ReplayOptions) -> rrb.Blueprint:
    """Tab 1: the frame (or the 3D scene) over the graph on the left; Figure A1 large (both rewards
    on one plot), the reward parents below it and the contributions ranked at the current step.
    With --dynamics, the dynamics model's fit and six state dims a tab (the reward parents first).
    Legends hidden but for the reward's, small in a corner (names show on hover)."""
    view = (rrb.Spatial3DView(name="Scene", origin=f"/{E.SCENE}") if opts.scene3d or not opts.render
            else rrb.Spatial2DView(name="Camera", origin=f"/{E.CAMERA}"))
    hidden = rrb.PlotLegend(visible=False)
    s_par, _ = reward_parents(ckpt)
    quantities = by_quantity(ckpt.obs_labels, s_par)  # one plot each: angles and velocities on one axis read flat
    reward = rrb.TimeSeriesView(name="Figure A1: grounded r_t vs redistributed r~_t", origin=f"/{E.REWARD}",
                                plot_legend=rrb.PlotLegend(corner="RightBottom"))
    parents = [rrb.TimeSeriesView(name=f"Reward parents: {q}", origin=f"/{E.parents_root(q)}", plot_legend=hidden)
               for q in quantities]
    tabs = rrb.Tabs(
        rrb.TextDocumentView(name="Contributions to r~ at this step, ranked", origin=f"/{E.CONTRIBUTION_RANKED}"),
        rrb.TimeSeriesView(name="Running sums and the delayed return", origin=f"/{E.RETURN}",
                           plot_legend=rrb.PlotLegend(corner="LeftTop")),
        rrb.TimeSeriesView(name="Contributions to r~ over the episode (gradient x input)",
                           origin=f"/{E.CONTRIBUTION}", contents=[f"/{E.CONTRIBUTION}/ep*"], plot_legend=hidden),
        rrb.TimeSeriesView(name="Actions", origin=f"/{E.ACTION}", plot_legend=hidden),
        rrb.TimeSeriesView(name="Episode summaries", origin=f"/{E.SUMMARY}"))
    left = [view]
    if ckpt.masks is not None:
        left.append(rrb.Spatial2DView(name="Learned causal graph (the reward and its ancestors)",
                                      origin=f"/{E.GRAPH_VIEW}"))
    right = rrb.Vertical(reward, *parents, row_shares=[3.0] + [1.0] * len(parents)) if parents else reward
    # the frame and the graph down the whole left side (the graph's rows need the height for their
    # labels), Figure A1, the parents and the tabs on the right
    main = rrb.Horizontal(rrb.Vertical(*left, row_shares=[1.0, 1.9][:len(left)]),
                          rrb.Vertical(right, tabs, row_shares=[3.0, 1.3]), column_shares=[1.0, 1.6],
                          name="Rewards and frames")
    if ckpt.masks is None or not opts.dynamics:
        return rrb.Blueprint(main, collapse_panels=True)
    order = list(s_par) + [j for j in range(len(ckpt.obs_labels)) if j not in s_par]  # the reward parents first
    cells = [rrb.TimeSeriesView(name=ckpt.obs_labels[j], origin=f"/{E.dynamics_root(ckpt.obs_labels[j])}",
                                plot_legend=hidden) for j in order]
    if opts.imagine:
        cells.insert(0, rrb.TimeSeriesView(name="r~ on the real and the imagined states", origin=f"/{E.IMAGINATION}",
                                           plot_legend=rrb.PlotLegend(corner="LeftTop")))
    pages = [cells[k:k + DYNAMICS_PER_TAB] for k in range(0, len(cells), DYNAMICS_PER_TAB)]
    dyn_tabs = [rrb.Grid(*page, grid_columns=2, name=f"Dynamics {k * DYNAMICS_PER_TAB + 1}-"
                         f"{k * DYNAMICS_PER_TAB + len(page)}") for k, page in enumerate(pages)]
    dyn = rrb.Horizontal(rrb.TextDocumentView(name="Dynamics model: fit per state dim (black: actual, blue: "
                                              "predicted, faint: the ± 2 std band)", origin=f"/{E.DYNAMICS_SUMMARY}"),
                         rrb.Tabs(*dyn_tabs), column_shares=[1.0, 3.0],
                         name="Dynamics model: predicted vs actual next state")
    return rrb.Blueprint(rrb.Tabs(main, dyn, active_tab=opts.active_tab), collapse_panels=True)


class _Columns:
    """Per-step scalars buffered and sent as columns (one send per entity per chunk)."""

    def __init__(self, rec: rr.RecordingStream):
        self.rec = rec
        self.t_global: list[int] = []
        self.t_episode: list[int] = []
        self.data: dict[str, list] = {}

    def add(self, g: int, t: int, values: dict[str, float | np.ndarray]) -> None:
        self.t_global.append(g)
        self.t_episode.append(t)
        for k, v in values.items():
            self.data.setdefault(k, []).append(v)

    def flush(self) -> None:
        if not self.t_global:
            return
        idx = [rr.TimeColumn("step", sequence=self.t_global), rr.TimeColumn("episode_step", sequence=self.t_episode)]
        for ent, vals in self.data.items():
            arr = np.asarray(vals, np.float32).astype(np.float64)  # float32 values: half the bits compress away
            if arr.ndim == 1:
                cols = rr.Scalars.columns(scalars=arr)
            else:  # a vector per step: one scalar batch per row
                cols = rr.Scalars.columns(scalars=arr.reshape(-1)).partition([arr.shape[1]] * arr.shape[0])
            self.rec.send_columns(ent, indexes=idx, columns=cols)
        self.t_global, self.t_episode, self.data = [], [], {}


class _Scene:
    """MuJoCo geoms logged once (static), body poses per step as Transform3D columns."""

    def __init__(self, rec: rr.RecordingStream, env):
        import mujoco

        self.rec, self.mujoco = rec, mujoco
        u = env.unwrapped
        self.model, self.data = u.model, u.data
        m = self.model
        self.bodies = sorted({int(b) for b in m.geom_bodyid})
        self.poses: dict[int, tuple[list, list]] = {b: ([], []) for b in self.bodies}
        self.times: list[int] = []
        self._log_geoms()

    def _body_path(self, b: int) -> str:
        name = self.mujoco.mj_id2name(self.model, self.mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
        return E.scene_body(name)

    def _log_geoms(self) -> None:
        m, mj = self.model, self.mujoco
        T = mj.mjtGeom
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            path = f"{self._body_path(b)}/{E.slug(mj.mj_id2name(m, mj.mjtObj.mjOBJ_GEOM, g) or f'geom{g}')}"
            size, typ = m.geom_size[g], int(m.geom_type[g])
            rgba = (np.clip(m.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
            pos, q = m.geom_pos[g], m.geom_quat[g]
            self.rec.log(path, rr.Transform3D(translation=pos, quaternion=rr.Quaternion(xyzw=[q[1], q[2], q[3], q[0]])),
                         static=True)
            if typ == T.mjGEOM_CAPSULE:
                arch = rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]], colors=[rgba])
            elif typ == T.mjGEOM_CYLINDER:
                arch = rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[rgba])
            elif typ == T.mjGEOM_SPHERE:
                arch = rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[rgba], fill_mode="solid")
            elif typ == T.mjGEOM_ELLIPSOID:
                arch = rr.Ellipsoids3D(half_sizes=[size], colors=[rgba], fill_mode="solid")
            elif typ == T.mjGEOM_BOX:
                arch = rr.Boxes3D(half_sizes=[size], colors=[rgba], fill_mode="solid")
            elif typ == T.mjGEOM_PLANE:
                hx, hy = (size[0] or 20.0), (size[1] or 20.0)
                arch = rr.Boxes3D(half_sizes=[[hx, hy, 0.001]], colors=[[200, 200, 200, 255]], fill_mode="solid")
            elif typ == T.mjGEOM_MESH:
                mid = int(m.geom_dataid[g])
                v0, nv = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
                f0, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
                arch = rr.Mesh3D(vertex_positions=m.mesh_vert[v0:v0 + nv], triangle_indices=m.mesh_face[f0:f0 + nf],
                                 albedo_factor=rgba)
            else:
                continue
            self.rec.log(path, arch, static=True)

    def add(self, g: int) -> None:
        d = self.data
        self.times.append(g)
        for b in self.bodies:
            self.poses[b][0].append(d.xpos[b].copy())
            q = d.xquat[b]
            self.poses[b][1].append([q[1], q[2], q[3], q[0]])

    def flush(self) -> None:
        if not self.times:
            return
        idx = [rr.TimeColumn("step", sequence=self.times)]
        for b in self.bodies:
            tr, qu = self.poses[b]
            self.rec.send_columns(self._body_path(b), indexes=idx,
                                  columns=rr.Transform3D.columns(translation=np.array(tr), quaternion=np.array(qu)))
            self.poses[b] = ([], [])
        self.times = []


class _Beliefs:
    """What the learned model believes, per step of the replay: phi_dyn's prediction of s_{t+1}
    (and an imagined rollout of H steps from each real s_{kH}, :func:`grd_viz.view.beliefs.imagine`)
    per state dim, and, with edits, the edited model's r~ and prediction. One entity per state
    dim, a scalar batch per row."""

    SERIES = (("actual next state", (17, 17, 17)), ("predicted (mixture mean)", (31, 119, 180)),
              ("mean - 2 std", (31, 119, 180, 70)), ("mean + 2 std", (31, 119, 180, 70)))

    def __init__(self, agent, ckpt: Checkpoint, opts: ReplayOptions):
        self.model = LearnedModel(agent, ckpt.method)
        self.edited = self.model.edited(opts.edits) if opts.edits else None
        self.dynamics, self.horizon = opts.dynamics, opts.imagine if opts.dynamics else 0
        self.labels = ckpt.obs_labels
        self.what = opts.edits.describe(ckpt.obs_labels, ckpt.act_labels) if opts.edits else ""
        self.start_episode()

    def start_episode(self) -> None:
        self.pending: dict[int, tuple[np.ndarray, float]] = {}  # imagined (s_{t+1}, r~) of the segment under way
        self.rows: list[tuple] = []

    def log_static(self, rec, k: int) -> None:
        if self.edited is not None:
            color = (245, 133, 24)
            rec.log(E.reward(k, "edited"), rr.SeriesLines(names=f"r~ edited: {self.what} (ep {k})", colors=color),
                    static=True)
            rec.log(E.running_sum(k, "edited"), rr.SeriesLines(names=f"sum r~ edited (ep {k})", colors=color),
                    static=True)
        if self.horizon:
            rec.log(E.imagination(k), rr.SeriesLines(
                names=["r~ on the real states", f"r~ on the imagined states (H={self.horizon})"],
                colors=[(228, 87, 86), (245, 133, 24)]), static=True)
        if not self.dynamics:
            return
        names, colors = [n for n, _ in self.SERIES], [c for _, c in self.SERIES]
        if self.horizon:
            names.append(f"imagined ({self.horizon} steps from each real s_{{kH}})")
            colors.append((245, 133, 24))
        if self.edited is not None:
            names.append("predicted by the edited model")
            colors.append((228, 87, 86))
        for label in self.labels:
            rec.log(E.dynamics(label, k), rr.SeriesLines(names=names, colors=colors,
                                                          widths=[1.5, 1.5, 0.8, 0.8] + [1.2] * (len(names) - 4)),
                    static=True)

    def chunk(self, k: int, ts: list[int], rows: dict[str, np.ndarray], learned_r) -> list[dict]:
        """Per row of the chunk (``rows``: its obs, act, next_obs), the values to log (entity ->
        scalar or vector); ``learned_r`` is r~ of the model as learned on these rows."""
        obs, act, nxt = rows["obs"], rows["act"], rows["next_obs"]
        out: list[dict] = [{} for _ in ts]
        pred = self.model.predict(obs, act, t0=ts[0]) if self.dynamics else None
        imagined = [self._imagined(t, obs[row]) for row, t in enumerate(ts)] if self.horizon else None
        edited_r = edited_p = None
        if self.edited is not None:
            edited_r = self.edited.reward(obs, act, t0=ts[0])
            edited_p = self.edited.predict(obs, act, t0=ts[0]) if self.dynamics else None
        for row, v in enumerate(out):
            if edited_r is not None:
                v[E.reward(k, "edited")] = float(edited_r[row])
            if imagined is not None:
                v[E.imagination(k)] = np.array([learned_r[row], imagined[row][1]])
            if pred is None:
                continue
            cols = [nxt[row], pred.mean[row], pred.lower[row], pred.upper[row]]
            if imagined is not None:
                cols.append(imagined[row][0])
            if edited_p is not None:
                cols.append(edited_p.mean[row])
            table = np.stack(cols, axis=1)  # (d_s, series)
            for j, label in enumerate(self.labels):
                v[E.dynamics(label, k)] = table[j]
        self.rows.append((obs, act, nxt, edited_r))
        return out

    def _imagined(self, t: int, real: np.ndarray) -> tuple[np.ndarray, float]:
        """The imagined s_{t+1} and r~ of step t: every H steps a segment of H imagined steps
        starts from the real state (so segments cross the replay's chunks)."""
        if t % self.horizon == 0 or t not in self.pending:
            im = imagine(self.model, real.astype(np.float32), self.horizon, start=t)
            self.pending = {t + h: (im.obs[h + 1], float(im.reward[h])) for h in range(self.horizon)}
        return self.pending.pop(t)

    def end_episode(self, rec, k: int, original_sum: float) -> list[str]:
        """The episode's dynamics summary (logged, and as lines for the terminal)."""
        lines: list[str] = []
        if not self.rows:
            return lines
        if self.dynamics:
            obs, act, nxt = (np.concatenate([r[i] for r in self.rows]) for i in range(3))
            rows = dynamics_summary(self.model, obs, act, nxt, self.labels)
            rec.log(E.DYNAMICS_SUMMARY, rr.TextDocument(self._fit_table(k, rows), media_type="text/markdown"))
            worst = max(rows, key=lambda r: r["nll"])
            inside = float(np.mean([r["inside_band"] for r in rows]))
            lines.append(f"  dynamics: {100 * inside:.1f}% of s_{{t+1}} inside mean ± 2 std, mean NLL "
                         f"{np.mean([r['nll'] for r in rows]):.3f} (worst: {worst['dim']}, NLL {worst['nll']:.3f})")
        if self.edited is not None:
            edited = float(np.concatenate([r[3] for r in self.rows]).sum())
            lines.append(f"  edited ({self.what}): sum r~ {edited:.3f} vs {original_sum:.3f} as learned "
                         f"({edited - original_sum:+.3f})")
            rec.log(E.summary("redistributed_edited"), rr.Scalars(edited))
        self.start_episode()
        return lines

    def _fit_table(self, k: int, rows: list[dict]) -> str:
        text = [f"# Dynamics model, episode {k}\n", "Per state dim over the episode: the mean NLL of the actual "
                "s_{t+1} under phi_dyn's mixture, the RMSE of its mean, and the share of actual values inside "
                "the band mean ± 2 std (in band), and the actual values' std for scale.\n",
                "In the plots: black the actual s_{t+1}, blue phi_dyn's mean, light blue mean ± 2 std"
                + (f", orange the state imagined {self.horizon} steps ahead from each real s_{{kH}}"
                   if self.horizon else "")
                + (", red the edited model's prediction" if self.edited is not None else "") + ".\n",
                "| state dim | NLL | RMSE | std | in band |", "| --- | --- | --- | --- | --- |"]
        text += [f"| {r['dim']} | {r['nll']:.2f} | {r['rmse']:.3g} | {r['actual_std']:.3g} | "
                 f"{100 * r['inside_band']:.0f}% |" for r in rows]
        return "\n".join(text)


def open_replay_env(ckpt: Checkpoint, opts: ReplayOptions):
    """The env a replay runs on (checked and, unless --no-render / --scene3d, rendering)."""
    return open_env(ckpt, opts.env_id, render=opts.render and not opts.scene3d, width=opts.width,
                    height=opts.height, max_steps=opts.max_steps)


class _Models:
    """The models a replay scores each chunk with: the checkpoint's agent, the compared ones that
    have a per-step reward model, what the learned model believes (with --dynamics or edits), and
    the reward parents' indices and their plots by physical quantity."""

    def __init__(self, ckpt: Checkpoint, opts: ReplayOptions, compare: list[Checkpoint]):
        self.ckpt, self.opts = ckpt, opts
        self.agent = ckpt.agent()
        self.others = [(f"{o.method}_s{o.config.seed}", a) for o in compare if (a := o.agent()).has_reward_model]
        self.beliefs = _Beliefs(self.agent, ckpt, opts) if ckpt.masks is not None and (opts.dynamics or opts.edits) else None
        self.s_par, self.a_par = reward_parents(ckpt)
        self.groups = by_quantity(ckpt.obs_labels, self.s_par)  # parents: one plot per quantity


class _Episode:
    """One episode's logging: its static series, then each chunk of steps as columns, the running
    sums carried from chunk to chunk, and its summary at the end."""

    def __init__(self, rec: rr.RecordingStream, cols: "_Columns", models: _Models, k: int):
        self.rec, self.cols, self.m, self.k = rec, cols, models, k
        self.sums = {"grounded": 0.0, "redistributed": 0.0, "edited": 0.0}
        self.grounded: list[float] = []
        self.redistributed: list[float] = []
        self._log_static()

    def _log_static(self) -> None:
        rec, k, m, ckpt = self.rec, self.k, self.m, self.m.ckpt
        for name, color in {"grounded": (110, 110, 110), "redistributed": (228, 87, 86)}.items():
            rec.log(E.reward(k, name), rr.SeriesLines(names=f"{name} (ep {k})", colors=color), static=True)
            rec.log(E.running_sum(k, name), rr.SeriesLines(names=f"sum {name} (ep {k})", colors=color), static=True)
        for n, _ in m.others:
            rec.log(E.reward(k, f"redistributed_{n}"), rr.SeriesLines(names=f"redistributed {n} (ep {k})"), static=True)
        rec.log(E.running_sum(k, "delayed"), rr.SeriesPoints(names=f"delayed return R (ep {k})", markers="diamond",
                                                             marker_sizes=6.0), static=True)
        for q, idx in m.groups.items():
            rec.log(E.parents(q, k), rr.SeriesLines(names=[ckpt.obs_labels[i] for i in idx]), static=True)
        rec.log(E.action(k), rr.SeriesLines(names=list(ckpt.act_labels)), static=True)
        if len(m.s_par) + len(m.a_par):
            rec.log(E.contribution(k), rr.SeriesLines(names=[ckpt.obs_labels[i] for i in m.s_par]
                                                      + [ckpt.act_labels[j] for j in m.a_par]), static=True)
        if m.beliefs is not None:
            m.beliefs.log_static(rec, k)

    def chunk(self, buf: list) -> None:
        """Score and log a chunk of (global step, Step) rows."""
        m, k = self.m, self.k
        rows = {name: np.array([getattr(s, attr) for _, s in buf], np.float32)
                for name, attr in (("obs", "obs"), ("act", "action"), ("next_obs", "next_obs"))}
        pred = m.agent.predicted_reward(rows["obs"], rows["act"], rows["next_obs"])
        extra = {n: a.predicted_reward(rows["obs"], rows["act"], rows["next_obs"]) for n, a in m.others}
        contrib = self._contributions(rows)
        believed = m.beliefs.chunk(k, [s.t for _, s in buf], rows, pred) if m.beliefs is not None else None
        for row, (g, st) in enumerate(buf):
            v: dict = {E.reward(k, "grounded"): st.grounded}
            if believed is not None:
                v.update(believed[row])
            self._add(v, "grounded", st.grounded)
            if E.reward(k, "edited") in v:
                self._add(v, "edited", v[E.reward(k, "edited")])
            if pred is not None:
                v[E.reward(k, "redistributed")] = float(pred[row])
                self._add(v, "redistributed", float(pred[row]))
            for n, p in extra.items():
                v[E.reward(k, f"redistributed_{n}")] = float(p[row])
            for q, idx in m.groups.items():
                v[E.parents(q, k)] = rows["obs"][row, idx]
            v[E.action(k)] = rows["act"][row]
            if contrib is not None:
                v[E.contribution(k)] = contrib[row]
            self.cols.add(g, st.t, v)
        self.cols.flush()
        if contrib is not None:
            self._log_ranked(buf, contrib)
        self.grounded += [s.grounded for _, s in buf]
        if pred is not None:
            self.redistributed += pred.tolist()

    RANKED = 8  # the inputs a step's ranked contributions list

    def _log_ranked(self, buf: list, contrib: np.ndarray) -> None:
        """Each step's contributions to r~, largest first, as a short text with bars (one column send)."""
        m, ckpt = self.m, self.m.ckpt
        names = [ckpt.obs_labels[i] for i in m.s_par] + [ckpt.act_labels[j] for j in m.a_par]
        texts = []
        for row, (_, st) in enumerate(buf):
            c = contrib[row]
            order = np.argsort(-np.abs(c))[:self.RANKED]
            top = float(np.abs(c[order[0]])) or 1.0
            lines = [f"**Step {st.t}** of episode {self.k}: what r~ rests on (gradient x input)", "",
                     "| input | contribution | |", "| --- | ---: | --- |"]
            lines += [f"| {names[i]} | {c[i]:+.3f} | {'█' * max(1, round(12 * abs(c[i]) / top))} |" for i in order]
            texts.append("\n".join(lines))
        self.rec.send_columns(E.CONTRIBUTION_RANKED, indexes=[rr.TimeColumn("step", sequence=[g for g, _ in buf]),
                                                              rr.TimeColumn("episode_step", sequence=[s.t for _, s in buf])],
                              columns=rr.TextDocument.columns(text=texts, media_type=["text/markdown"] * len(texts)))

    def _add(self, v: dict, series: str, x: float) -> None:
        self.sums[series] += x
        v[E.running_sum(self.k, series)] = self.sums[series]

    def _contributions(self, rows: dict[str, np.ndarray]) -> np.ndarray | None:
        m = self.m
        if not m.opts.contributions or not len(m.s_par) + len(m.a_par):
            return None
        attr = attributions(m.agent, rows["obs"], rows["act"], rows["next_obs"])
        return None if attr is None else np.concatenate([attr[0][:, m.s_par], attr[1][:, m.a_par]], axis=1)

    def end(self, seed: int, g: int) -> tuple[EpisodeSummary, list[str]]:
        """The delayed return at the last step, the summary on its own timeline, what to print."""
        rec, k = self.rec, self.k
        has_model = self.m.agent.has_reward_model
        s = summarize(k, seed, np.array(self.grounded), np.array(self.redistributed) if has_model else None)
        rec.set_time("step", sequence=g - 1)
        rec.set_time("episode_step", sequence=s.length - 1)
        rec.log(E.running_sum(k, "delayed"), rr.Scalars(s.grounded_return))
        more = self.m.beliefs.end_episode(rec, k, s.redistributed_return) if self.m.beliefs is not None else []
        rec.set_time("episode", sequence=k)
        rec.log(E.summary("return"), rr.Scalars(s.grounded_return))
        if math.isfinite(s.redistributed_return):
            rec.log(E.summary("redistributed_return"), rr.Scalars(s.redistributed_return))
        for name in ("corr", "mse"):
            x = getattr(s, name)
            if math.isfinite(x):
                rec.log(E.summary(name), rr.Scalars(x))
        rec.log(E.summary("text"), rr.TextLog(s.line()))
        rec.reset_time()
        return s, more


def replay(ckpt: Checkpoint | str | Path, rec: rr.RecordingStream, opts: ReplayOptions | None = None,
           compare: list[Checkpoint] | None = None, echo=print, env=None) -> list[EpisodeSummary]:
    """Roll the checkpoint's policy out for ``opts.episodes`` episodes, logging to ``rec``.
    ``env``: one from :func:`open_replay_env` (opened here if not given; closed at the end)."""
    opts = opts or ReplayOptions()
    opts.check()
    ckpt = ckpt if isinstance(ckpt, Checkpoint) else load_checkpoint(ckpt)
    compare = compare or []
    check_comparable(ckpt, compare)
    if opts.edits and ckpt.masks is None:
        raise GrdVizError(f"{ckpt.path}: method {ckpt.method!r} learns no causal graph to edit: --cut, --add and "
                          f"--set need a GRD checkpoint")
    models = _Models(ckpt, opts, compare)
    render = opts.render and not opts.scene3d
    env = env or open_replay_env(ckpt, opts)
    video = None
    summaries: list[EpisodeSummary] = []
    bar = _progress(ckpt, opts)
    threads = single_thread()
    threads.__enter__()
    try:
        _log_about(rec, ckpt, models)
        scene = _Scene(rec, env) if opts.scene3d else None
        cols = _Columns(rec)
        video = _video(env, opts)
        g = 0  # the global step
        for k in range(opts.episodes):
            episode, buf, frames = _Episode(rec, cols, models, k), [], []
            for st in steps(models.agent, env, opts.seed + k, opts.render_every if render else 0, opts.max_steps):
                check_interrupt()
                if st.frame is not None:
                    rec.set_time("step", sequence=g)
                    rec.set_time("episode_step", sequence=st.t)
                    rec.log(E.CAMERA, rr.EncodedImage(contents=encode_jpeg(st.frame, opts.jpeg_quality),
                                                      media_type="image/jpeg"))
                    if video is not None:
                        frames.append((st.t, st.frame))
                if scene is not None:
                    scene.add(g)
                buf.append((g, st))
                g += 1
                bar.update(1)
                if len(buf) >= CHUNK or st.done:
                    episode.chunk(buf)
                    if scene is not None:
                        scene.flush()
                    buf = []
            summary, more = episode.end(opts.seed + k, g)
            summaries.append(summary)
            if video is not None:
                video.episode(frames, np.array(episode.grounded),
                              np.array(episode.redistributed) if models.agent.has_reward_model else None)
            bar.total = bar.n + (opts.episodes - k - 1) * bar.per_episode if bar.per_episode else None  # an early end
            bar.clear()
            for line in [summary.line(), *more]:
                echo(line)
    finally:
        bar.close()
        threads.__exit__(None, None, None)
        close_env(env)
        if video is not None:
            video.close()
    if video is not None:
        echo(f"{video.path}: {video.frames} frames written")
    return summaries


def _video(env, opts: ReplayOptions):
    """The .mp4 writer of ``--video`` (None without), at the env's real time."""
    if opts.video is None:
        return None
    from grd_viz.view.video import VideoWriter

    dt = float(getattr(env.unwrapped, "dt", 0.05) or 0.05)
    return VideoWriter(opts.video, fps=1.0 / (dt * opts.render_every))


def _progress(ckpt: Checkpoint, opts: ReplayOptions):
    from tqdm import tqdm

    per_episode = min(opts.max_steps or ckpt.env.max_episode_steps, ckpt.env.max_episode_steps or opts.max_steps)
    bar = tqdm(total=opts.episodes * per_episode if per_episode else None, disable=not opts.progress, unit="step",
               desc="replay", dynamic_ncols=True, leave=False)
    bar.per_episode = per_episode
    return bar


def _log_about(rec, ckpt: Checkpoint, models: _Models) -> None:
    if ckpt.masks is not None:  # the same readable default as grd-viz graph: the reward and its ancestors
        from grd_viz.view.graph import MaskSet, reward_graph

        rerun_io.log_graph(rec, E.GRAPH, reward_graph(MaskSet.from_checkpoint(ckpt), slices=2), static=True)
    parents = (", ".join(ckpt.obs_labels[i] for i in models.s_par) if ckpt.masks is not None
               else "(no masks: all state dims)")
    rec.log(E.ABOUT, rr.TextDocument(
        f"# {ckpt.env.id} · {ckpt.method} · step {ckpt.step}\n\n"
        f"Checkpoint `{ckpt.path}`.\n\nReward parents: {parents}.\n\n"
        + (f"Compared with: {', '.join(n for n, _ in models.others)}.\n" if models.others else ""),
        media_type="text/markdown"), static=True)
