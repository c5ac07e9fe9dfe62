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
with one entity per series, every flush wrote one Rerun chunk per series, and those chunks'
overhead was 1.9 MB of a 1000-step replay.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr  # noqa: E402, I001  (after rerun_io set the log level)
import rerun.blueprint as rrb  # noqa: E402

from grd_viz.envs.labels import by_quantity
from grd_viz.errors import GrdVizError
from grd_viz.learn.runstate import Checkpoint, load_checkpoint
from grd_viz.view.beliefs import Edits, LearnedModel, dynamics_summary
from grd_viz.view.rerun_io import log_graph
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


@dataclass
class ReplayOptions:
    episodes: int = 1
    seed: int = 0
    width: int = 320
    height: int = 240
    render_every: int = 1     # render every K-th step
    render: bool = True
    scene3d: bool = False
    max_steps: int = 0        # 0: the env's episode limit
    progress: bool = False    # a progress bar on stderr (the CLI's default)
    contributions: bool = True
    jpeg_quality: int = 22  # MuJoCo frames (a checkered floor) stay clear at a small size
    env_id: str | None = None  # replay on another env id (checked against the checkpoint's spaces)
    dynamics: bool = False    # log phi_dyn's predictions (GRD checkpoints; --dynamics)
    imagine: int = 25         # H of the imagined rollouts with dynamics (0: none)
    edits: Edits | None = None  # interventions on the learned model (--cut, --add, --set, --at)
    active_tab: int | None = None  # the blueprint's tab shown first (None: Rerun's default, the first)

    def check(self) -> None:
        for name, top in (("episodes", 10_000), ("width", 4096), ("height", 4096), ("render_every", 10**9)):
            if not 1 <= getattr(self, name) <= top:
                raise GrdVizError(f"--{name.replace('_', '-')} must be in 1..{top} (got {getattr(self, name)})")
        if self.max_steps < 0:
            raise GrdVizError(f"--max-steps must be >= 0 (got {self.max_steps})")
        if not 0 <= self.imagine <= 10_000:
            raise GrdVizError(f"--imagine must be in 0..10000 (got {self.imagine})")
        if not 1 <= self.jpeg_quality <= 100:
            raise GrdVizError(f"--jpeg-quality must be in 1..100 (got {self.jpeg_quality})")


def encode_jpeg(frame: np.ndarray, quality: int) -> bytes:
    """Baseline JPEG with optimised Huffman tables (about 15% smaller than without, same pixels)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(frame)).save(buf, format="JPEG", quality=quality, optimize=True)
    return buf.getvalue()


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in text)


def blueprint(ckpt: Checkpoint, opts: ReplayOptions) -> rrb.Blueprint:
    """Tab 1: the camera (or the 3D scene), both rewards on one plot, the reward parents, and the
    graph. Tab 2 (GRD): the dynamics model's fit and one plot per state dim."""
    view = (rrb.Spatial3DView(name="Scene", origin="/scene") if opts.scene3d or not opts.render
            else rrb.Spatial2DView(name="Camera", origin="/camera"))
    s_par, _ = reward_parents(ckpt)
    quantities = by_quantity(ckpt.obs_labels, s_par)  # one plot each: angles and velocities on one axis read flat
    right = [rrb.TimeSeriesView(name="Reward: grounded r_t vs redistributed r~_t", origin="/reward"),
             *[rrb.TimeSeriesView(name=f"Reward parents: {q}", origin=f"/parents/{_slug(q)}") for q in quantities]]
    tabs = [
        rrb.TimeSeriesView(name="Running sums and the delayed return", origin="/return"),
        rrb.TimeSeriesView(name="Contribution to r~ (gradient x input)", origin="/contribution"),
        rrb.TimeSeriesView(name="Actions", origin="/action"),
        rrb.TimeSeriesView(name="Episode summaries", origin="/summary"),
    ]
    tabs = rrb.Tabs(*tabs)
    left = [view]
    if ckpt.masks is not None:
        left.append(rrb.Spatial2DView(name="Learned causal graph (the reward and its ancestors)",
                                      origin="/graph_view"))
    main = rrb.Horizontal(rrb.Vertical(*left), rrb.Vertical(*right, tabs), name="Rewards and frames")
    if ckpt.masks is None or not opts.dynamics:
        return rrb.Blueprint(main, collapse_panels=True)
    hidden = rrb.PlotLegend(visible=False)  # one legend, in the first plot: in every small plot they hide the lines
    cells = [rrb.TimeSeriesView(name=label, origin=f"/dynamics/{_slug(label)}",
                                plot_legend=rrb.PlotLegend(corner="LeftTop") if j == 0 else hidden)
             for j, label in enumerate(ckpt.obs_labels)]
    if opts.imagine:
        cells.append(rrb.TimeSeriesView(name="r~ on the real and the imagined states", origin="/imagination/reward",
                                        plot_legend=rrb.PlotLegend(corner="LeftTop")))
    dyn = rrb.Horizontal(rrb.TextDocumentView(name="Dynamics model: fit per state dim", origin="/dynamics/summary"),
                         rrb.Grid(*cells, grid_columns=3 if len(cells) <= 12 else 4), column_shares=[1.2, 3],
                         name="Dynamics model: predicted vs actual s_{t+1}")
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
        return f"scene/{_slug(name)}"

    def _log_geoms(self) -> None:
        m, mj = self.model, self.mujoco
        T = mj.mjtGeom
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            path = f"{self._body_path(b)}/{_slug(mj.mj_id2name(m, mj.mjtObj.mjOBJ_GEOM, g) or f'geom{g}')}"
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
    (and an imagined rollout of H steps from each real s_{kH}) per state dim, and, with edits,
    the edited model's r~ and prediction. One entity per state dim, a scalar batch per row."""

    SERIES = (("actual s_{t+1}", (51, 51, 51)), ("predicted (mixture mean)", (76, 120, 168)),
              ("mean - 2 std", (160, 185, 215)), ("mean + 2 std", (160, 185, 215)))

    def __init__(self, agent, ckpt: Checkpoint, opts: ReplayOptions):
        self.model = LearnedModel(agent, ckpt.method)
        self.edited = self.model.edited(opts.edits) if opts.edits else None
        self.dynamics, self.horizon = opts.dynamics, opts.imagine if opts.dynamics else 0
        self.labels, self.act_labels = ckpt.obs_labels, ckpt.act_labels
        self.slugs = [_slug(label) for label in ckpt.obs_labels]
        self.what = opts.edits.describe(ckpt.obs_labels, ckpt.act_labels) if opts.edits else ""
        self.start_episode()

    def start_episode(self) -> None:
        self.imagined_state = None
        self.rows: list[tuple] = []

    def log_static(self, rec, k: int) -> None:
        if self.edited is not None:
            color = (245, 133, 24)
            rec.log(f"reward/ep{k}/edited", rr.SeriesLines(names=f"r~ edited: {self.what} (ep {k})", colors=color),
                    static=True)
            rec.log(f"return/ep{k}/edited", rr.SeriesLines(names=f"sum r~ edited (ep {k})", colors=color), static=True)
        if self.horizon:
            rec.log(f"imagination/reward/ep{k}", rr.SeriesLines(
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
        for slug in self.slugs:
            rec.log(f"dynamics/{slug}/ep{k}", rr.SeriesLines(names=names, colors=colors), static=True)

    def chunk(self, k: int, ts: list[int], obs, act, nxt, learned_r) -> list[dict]:
        """Per row of the chunk, the values to log (entity -> scalar or vector); ``learned_r`` is
        r~ of the model as learned on these rows (the replay's own redistributed reward)."""
        out = [{} for _ in ts]
        pred = self.model.predict(obs, act, t0=ts[0]) if self.dynamics else None
        imagined, imagined_r = self._imagine(ts, obs) if self.horizon else (None, None)
        if self.edited is not None:
            edited_r = self.edited.reward(obs, act, t0=ts[0])
            edited_p = self.edited.predict(obs, act, t0=ts[0]) if self.dynamics else None
        for row in range(len(ts)):
            v = out[row]
            if self.edited is not None:
                v[f"reward/ep{k}/edited"] = float(edited_r[row])
            if imagined_r is not None:
                v[f"imagination/reward/ep{k}"] = np.array([learned_r[row], imagined_r[row]])
            if pred is None:
                continue
            cols = [nxt[row], pred.mean[row], pred.lower[row], pred.upper[row]]
            if imagined is not None:
                cols.append(imagined[row])
            if self.edited is not None:
                cols.append(edited_p.mean[row])
            table = np.stack(cols, axis=1)  # (d_s, series)
            for j, slug in enumerate(self.slugs):
                v[f"dynamics/{slug}/ep{k}"] = table[j]
        self.rows.append((obs, act, nxt, None if self.edited is None else edited_r))
        return out

    def _imagine(self, ts, obs):
        """The imagined s_{t+1} and r~ for each step of the chunk, carried across chunks: every H
        steps the imagined state restarts from the real one."""
        nxt = np.zeros(obs.shape, np.float64)
        rew = np.zeros(len(ts), np.float64)
        m = self.model
        for row, t in enumerate(ts):
            if t % self.horizon == 0 or self.imagined_state is None:
                self.imagined_state = obs[row].astype(np.float32)
            s = self.imagined_state
            a = m.agent.act(s, deterministic=True)
            rew[row] = m.reward(s[None], a[None], t0=t)[0]
            self.imagined_state = m.predict(s[None], a[None], t0=t).mean[0].astype(np.float32)
            nxt[row] = self.imagined_state
        return nxt, rew

    def end_episode(self, rec, k: int, original_sum: float) -> list[str]:
        """The episode's dynamics summary (logged, and as lines for the terminal)."""
        lines = []
        if not self.rows:
            return lines
        obs, act, nxt = (np.concatenate([r[i] for r in self.rows]) for i in range(3))
        if self.dynamics:
            rows = dynamics_summary(self.model, obs, act, nxt, self.labels)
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
            rec.log("dynamics/summary", rr.TextDocument("\n".join(text), media_type="text/markdown"))
            worst = max(rows, key=lambda r: r["nll"])
            inside = float(np.mean([r["inside_band"] for r in rows]))
            lines.append(f"  dynamics: {100 * inside:.1f}% of s_{{t+1}} inside mean ± 2 std, mean NLL "
                         f"{np.mean([r['nll'] for r in rows]):.3f} (worst: {worst['dim']}, NLL {worst['nll']:.3f})")
        if self.edited is not None:
            edited = float(np.concatenate([r[3] for r in self.rows]).sum())
            lines.append(f"  edited ({self.what}): sum r~ {edited:.3f} vs {original_sum:.3f} as learned "
                         f"({edited - original_sum:+.3f})")
            rec.log("summary/redistributed_edited", rr.Scalars(edited))
        self.start_episode()
        return lines


def open_replay_env(ckpt: Checkpoint, opts: ReplayOptions):
    """The env a replay runs on (checked and, unless --no-render / --scene3d, rendering)."""
    return open_env(ckpt, opts.env_id, render=opts.render and not opts.scene3d, width=opts.width,
                    height=opts.height, max_steps=opts.max_steps)


def replay(ckpt: Checkpoint | str | Path, rec: rr.RecordingStream, opts: ReplayOptions | None = None,
           compare: list[Checkpoint] | None = None, echo=print, env=None) -> list[EpisodeSummary]:
    """Roll the checkpoint's policy out for ``opts.episodes`` episodes, logging to ``rec``.
    ``env``: one from :func:`open_replay_env` (opened here if not given; closed at the end)."""
    opts = opts or ReplayOptions()
    opts.check()
    ckpt = ckpt if isinstance(ckpt, Checkpoint) else load_checkpoint(ckpt)
    compare = compare or []
    check_comparable(ckpt, compare)
    agent = ckpt.agent()
    others = [(f"{o.method}_s{o.config.seed}", o.agent()) for o in compare]
    others = [(n, a) for n, a in others if a.has_reward_model]
    if opts.edits and ckpt.masks is None:
        raise GrdVizError(f"{ckpt.path}: method {ckpt.method!r} learns no causal graph to edit: --cut, --add and "
                          f"--set need a GRD checkpoint")
    beliefs = _Beliefs(agent, ckpt, opts) if ckpt.masks is not None and (opts.dynamics or opts.edits) else None
    render = opts.render and not opts.scene3d
    env = env or open_replay_env(ckpt, opts)
    obs_labels, act_labels = ckpt.obs_labels, ckpt.act_labels
    s_par, a_par = reward_parents(ckpt)
    groups = {_slug(q): idx for q, idx in by_quantity(obs_labels, s_par).items()}  # parents, one plot per quantity
    summaries: list[EpisodeSummary] = []
    from tqdm import tqdm

    per_episode = min(opts.max_steps or ckpt.env.max_episode_steps, ckpt.env.max_episode_steps or opts.max_steps)
    bar = tqdm(total=opts.episodes * per_episode if per_episode else None, disable=not opts.progress, unit="step",
               desc="replay", dynamic_ncols=True, leave=False)
    threads = single_thread()
    threads.__enter__()
    try:
        _log_static(rec, ckpt, s_par, others)
        scene = _Scene(rec, env) if opts.scene3d else None
        cols = _Columns(rec)
        g = 0
        for k in range(opts.episodes):
            seed = opts.seed + k
            _log_episode_static(rec, k, obs_labels, act_labels, s_par, a_par, others, ckpt.masks is not None)
            if beliefs is not None:
                beliefs.log_static(rec, k)
            buf: list = []
            grounded_all, pred_all = [], []
            sums = {"grounded": 0.0, "redistributed": 0.0, "edited": 0.0, **{n: 0.0 for n, _ in others}}
            for st in steps(agent, env, seed, opts.render_every if render else 0, opts.max_steps):
                if st.frame is not None:
                    rec.set_time("step", sequence=g)
                    rec.set_time("episode_step", sequence=st.t)
                    rec.log("camera", rr.EncodedImage(contents=encode_jpeg(st.frame, opts.jpeg_quality),
                                                      media_type="image/jpeg"))
                if scene is not None:
                    scene.add(g)
                buf.append((g, st))
                g += 1
                bar.update(1)
                if len(buf) >= CHUNK or st.done:
                    gr, pr = _log_chunk(cols, k, buf, agent, others, s_par, a_par, sums, opts.contributions,
                                        groups, beliefs)
                    grounded_all.extend(gr)
                    if pr is not None:
                        pred_all.extend(pr)
                    if scene is not None:
                        scene.flush()
                    buf = []
            summary = summarize(k, seed, np.array(grounded_all), np.array(pred_all) if agent.has_reward_model else None)
            rec.set_time("step", sequence=g - 1)
            rec.set_time("episode_step", sequence=summary.length - 1)
            rec.log(f"return/ep{k}/delayed", rr.Scalars(summary.grounded_return))
            more = beliefs.end_episode(rec, k, summary.redistributed_return) if beliefs is not None else []
            _log_summary(rec, k, summary)
            summaries.append(summary)
            bar.total = bar.n + (opts.episodes - k - 1) * per_episode if per_episode else None  # an early end
            bar.clear()
            echo(summary.line())
            for line in more:
                echo(line)
    finally:
        bar.close()
        threads.__exit__(None, None, None)
        close_env(env)
    return summaries


def _log_static(rec, ckpt: Checkpoint, s_par, others) -> None:
    if ckpt.masks is not None:  # the same readable default as grd-viz graph: the reward and its ancestors
        from grd_viz.view.graph import MaskSet, reward_graph

        log_graph(rec, "graph", reward_graph(MaskSet.from_checkpoint(ckpt), slices=2), static=True)
    parents = ", ".join(ckpt.obs_labels[i] for i in s_par) if ckpt.masks is not None else "(no masks: all state dims)"
    rec.log("about", rr.TextDocument(
        f"# {ckpt.env.id} · {ckpt.method} · step {ckpt.step}\n\n"
        f"Checkpoint `{ckpt.path}`.\n\nReward parents: {parents}.\n\n"
        + (f"Compared with: {', '.join(n for n, _ in others)}.\n" if others else ""),
        media_type="text/markdown"), static=True)


def _log_episode_static(rec, k, obs_labels, act_labels, s_par, a_par, others, has_masks) -> None:
    colors = {"grounded": (110, 110, 110), "redistributed": (228, 87, 86)}
    for name, color in colors.items():
        rec.log(f"reward/ep{k}/{name}", rr.SeriesLines(names=f"{name} (ep {k})", colors=color), static=True)
        rec.log(f"return/ep{k}/{name}", rr.SeriesLines(names=f"sum {name} (ep {k})", colors=color), static=True)
    for n, _ in others:
        rec.log(f"reward/ep{k}/redistributed_{n}", rr.SeriesLines(names=f"redistributed {n} (ep {k})"), static=True)
    rec.log(f"return/ep{k}/delayed", rr.SeriesPoints(names=f"delayed return R (ep {k})", markers="diamond",
                                                     marker_sizes=6.0), static=True)
    for q, idx in by_quantity(obs_labels, s_par).items():
        rec.log(f"parents/{_slug(q)}/ep{k}", rr.SeriesLines(names=[obs_labels[i] for i in idx]), static=True)
    rec.log(f"action/ep{k}", rr.SeriesLines(names=list(act_labels)), static=True)
    if len(s_par) + len(a_par):
        rec.log(f"contribution/ep{k}", rr.SeriesLines(names=[obs_labels[i] for i in s_par]
                                                      + [act_labels[j] for j in a_par]), static=True)


def _log_chunk(cols: _Columns, k, buf, agent, others, s_par, a_par, sums, contributions, groups, beliefs=None):
    obs = np.array([s.obs for _, s in buf], np.float32)
    act = np.array([s.action for _, s in buf], np.float32)
    nxt = np.array([s.next_obs for _, s in buf], np.float32)
    grounded = [s.grounded for _, s in buf]
    pred = agent.predicted_reward(obs, act, nxt)
    extra = {n: a.predicted_reward(obs, act, nxt) for n, a in others}
    attr = attributions(agent, obs, act, nxt) if contributions else None
    contrib = None
    if attr is not None and len(s_par) + len(a_par):
        contrib = np.concatenate([attr[0][:, s_par], attr[1][:, a_par]], axis=1)
    believed = beliefs.chunk(k, [s.t for _, s in buf], obs, act, nxt, pred) if beliefs is not None else None
    for row, (g, st) in enumerate(buf):
        v: dict = {f"reward/ep{k}/grounded": st.grounded}
        if believed is not None:
            v.update(believed[row])
            if f"reward/ep{k}/edited" in v:
                sums["edited"] += v[f"reward/ep{k}/edited"]
                v[f"return/ep{k}/edited"] = sums["edited"]
        sums["grounded"] += st.grounded
        v[f"return/ep{k}/grounded"] = sums["grounded"]
        if pred is not None:
            sums["redistributed"] += float(pred[row])
            v[f"reward/ep{k}/redistributed"] = float(pred[row])
            v[f"return/ep{k}/redistributed"] = sums["redistributed"]
        for n, p in extra.items():
            v[f"reward/ep{k}/redistributed_{n}"] = float(p[row])
        for q, idx in groups.items():
            v[f"parents/{q}/ep{k}"] = obs[row, idx]
        v[f"action/ep{k}"] = act[row]
        if contrib is not None:
            v[f"contribution/ep{k}"] = contrib[row]
        cols.add(g, st.t, v)
    cols.flush()
    return grounded, (None if pred is None else pred.tolist())


def _log_summary(rec, k: int, s: EpisodeSummary) -> None:
    rec.set_time("episode", sequence=k)
    rec.log("summary/return", rr.Scalars(s.grounded_return))
    if math.isfinite(s.redistributed_return):
        rec.log("summary/redistributed_return", rr.Scalars(s.redistributed_return))
    for name in ("corr", "mse"):
        x = getattr(s, name)
        if math.isfinite(x):
            rec.log(f"summary/{name}", rr.Scalars(x))
    rec.log("summary/text", rr.TextLog(s.line()))
    rec.reset_time()
