"""Rolling a trained policy out, for the viewers: per-step grounded and redistributed rewards,
reward-parent values, per-dimension attributions and (optionally) rendered frames. No rerun, no
streamlit: ``grd_viz.view.replay`` streams what this produces, the dashboard draws it.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import torch

from grd_viz.envs.make import make_env
from grd_viz.errors import GrdVizError, NoFramesError
from grd_viz.learn.evaluation import pearson, steps
from grd_viz.learn.runstate import Checkpoint


@contextmanager
def single_thread():
    """One intra-op thread while rolling out: a single-row forward pass gains nothing from more,
    and on a busy machine their spin-waits cost milliseconds per step."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


@dataclass
class EpisodeSummary:
    episode: int
    seed: int
    length: int
    grounded_return: float        # sum of dense rewards (what the delayed reward reveals at the end)
    redistributed_return: float   # sum of r~ (NaN for a method without a reward model)
    corr: float                   # Pearson corr(r~_t, r_t) over the episode
    mse: float
    extra: dict[str, float] = field(default_factory=dict)

    def line(self) -> str:
        f = lambda x: "-" if not math.isfinite(x) else f"{x:.3f}"  # noqa: E731
        return (f"episode {self.episode} (seed {self.seed}): {self.length} steps, return {self.grounded_return:.2f}, "
                f"sum r~ {f(self.redistributed_return)}, corr(r~, r) {f(self.corr)}, mse {f(self.mse)}")


def open_env(ckpt: Checkpoint, env_id: str | None = None, render: bool = False, width: int = 320, height: int = 240,
             max_steps: int = 0):
    """The checkpoint's env (or ``env_id``), checked against the checkpoint's spaces; with
    ``render``, an rgb_array renderer of the given size, checked to really produce a frame.
    Each failure is a GrdVizError saying what to do (install the env, use its own env, set
    MUJOCO_GL or use --no-render)."""
    env_id = env_id or ckpt.env.id
    kwargs = ckpt.env.kwargs if env_id == ckpt.env.id else {}
    limit = max_steps or ckpt.env.max_episode_steps or 0
    env = make_env(env_id, kwargs, limit)  # is it installed, and are its spaces the checkpoint's?
    got_o, got_a = env.observation_space.shape[0], env.action_space.shape[0]
    if (got_o, got_a) != (ckpt.env.obs_dim, ckpt.env.act_dim):
        env.close()
        raise GrdVizError(f"{ckpt.path} was trained on {ckpt.env.id!r} ({ckpt.env.obs_dim} observation / "
                          f"{ckpt.env.act_dim} action dims) but {env_id!r} has {got_o} / {got_a}: replay it on "
                          f"{ckpt.env.id!r}, or pass a checkpoint trained on {env_id!r}")
    if not render:
        return env
    modes = env.metadata.get("render_modes", [])
    env.close()
    if "rgb_array" not in modes:
        raise NoFramesError(f"environment {env_id!r} does not render frames: use --no-render")
    try:
        env = make_env(env_id, kwargs, limit, render_mode="rgb_array", width=width, height=height)
        track_camera(env)
        env.reset(seed=0)
        env.grd_viz_frames = frame_source(env, width, height)
        frame = env.grd_viz_frames()
    except (GrdVizError, Exception) as e:  # the GL backend failing is not a user's bug: say what to do
        first = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise GrdVizError(f"no renderer available ({first}): set MUJOCO_GL=egl (or osmesa) for offscreen "
                          f"rendering, or use --no-render") from None
    if frame is None or np.asarray(frame).ndim != 3:
        env.close()
        raise NoFramesError(f"environment {env_id!r} does not render rgb frames: use --no-render")
    return env


class MujocoFrames:
    """Frames straight from ``mujoco.Renderer`` on the env's own model and data, through a camera
    that tracks the root body with the env's default camera settings (distance, elevation, ...).
    The same path as a bare MuJoCo render loop, without gymnasium's viewer layer."""

    def __init__(self, env, width: int, height: int):
        import mujoco

        u = env.unwrapped
        self.model, self.data, self.mujoco = u.model, u.data, mujoco
        g = self.model.vis.global_
        g.offwidth, g.offheight = max(g.offwidth, width), max(g.offheight, height)
        self.renderer = mujoco.Renderer(self.model, height=height, width=width)
        self.cam = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(self.model, self.cam)
        cfg = dict(getattr(getattr(u, "mujoco_renderer", None), "default_cam_config", None) or {})
        for key, value in cfg.items():
            if key == "type":
                continue
            if isinstance(value, np.ndarray):
                getattr(self.cam, key)[:] = value
            else:
                setattr(self.cam, key, value)
        self.cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        self.cam.trackbodyid = int(cfg.get("trackbodyid", 1))
        self.planes = self._floor_periods()

    def _floor_periods(self) -> dict[int, np.ndarray]:
        """Finite plane geoms (a floor) -> the period (x, y) of their texture pattern, in metres.
        MuJoCo collides with a plane everywhere but draws it only within its size (HalfCheetah:
        40 m, which a good policy leaves within ~150 steps, to run on through a dark void)."""
        m, mj = self.model, self.mujoco
        out = {}
        for i in range(m.ngeom):
            if m.geom_type[i] != mj.mjtGeom.mjGEOM_PLANE or m.geom_size[i][0] <= 0 or m.geom_size[i][1] <= 0:
                continue
            period = 2 * m.geom_size[i][:2].astype(np.float64)  # one repeat over the plane
            mat = m.geom_matid[i]
            if mat >= 0:
                rep = np.maximum(m.mat_texrepeat[mat].astype(np.float64), 1e-9)
                period = 1 / rep if m.mat_texuniform[mat] else period / rep
            out[i] = period
        return out

    def _follow_floor(self) -> None:
        """Move each drawn floor under the camera's target by whole texture periods (the pattern
        stays where it was on the ground): only the drawing changes, not the simulation."""
        scn = self.renderer.scene
        target = np.asarray(self.cam.lookat[:2], np.float64)
        for k in range(scn.ngeom):
            g = scn.geoms[k]
            if g.objtype == self.mujoco.mjtObj.mjOBJ_GEOM and g.objid in self.planes:
                period = self.planes[g.objid]
                origin = self.data.geom_xpos[g.objid][:2]
                g.pos[:2] = origin + np.round((target - origin) / period) * period

    def __call__(self) -> np.ndarray:
        self.renderer.update_scene(self.data, camera=self.cam)
        if self.planes:
            self._follow_floor()
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()


def frame_source(env, width: int, height: int):
    """A callable returning the current frame: MujocoFrames for a MuJoCo env, else env.render."""
    if getattr(env.unwrapped, "model", None) is not None and getattr(env.unwrapped, "data", None) is not None:
        try:
            return MujocoFrames(env, width, height)
        except (ImportError, AttributeError, TypeError):
            pass
    return env.render


def close_env(env) -> None:
    """Close the env and the frame renderer open_env attached to it."""
    frames = getattr(env, "grd_viz_frames", None)
    if frames is not None and hasattr(frames, "close"):
        frames.close()
    env.close()


def track_camera(env) -> None:
    """Make a MuJoCo env's default free camera follow its root body (HalfCheetah's and Ant's v5
    defaults stay put, and a running agent leaves the frame). Envs with a named or fixed camera,
    and non-MuJoCo envs, are left alone. Call before the first render."""
    r = getattr(env.unwrapped, "mujoco_renderer", None)
    if r is None or getattr(r, "camera_name", None) is not None or getattr(r, "camera_id", None) not in (None, -1):
        return
    import mujoco

    cfg = dict(getattr(r, "default_cam_config", None) or {})
    cfg.setdefault("trackbodyid", 1)
    cfg["type"] = mujoco.mjtCamera.mjCAMERA_TRACKING
    r.default_cam_config = cfg
    r.camera_id = None  # -1 makes gymnasium's viewer reset the camera to FREE at every render


def reward_parents(ckpt: Checkpoint) -> tuple[list[int], list[int]]:
    """Indices of the state and action reward parents (all dims for a method without masks)."""
    if ckpt.masks is None:
        return list(range(ckpt.env.obs_dim)), list(range(ckpt.env.act_dim))
    return ckpt.reward_parent_indices()


def attributions(agent, obs: np.ndarray, act: np.ndarray, next_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Gradient x input of r~ for every state and action dim, per step: ((T, d_s), (T, d_a)).

    For GRD a masked-out dim has zero attribution by construction. None without a reward model.
    """
    if not agent.has_reward_model:
        return None
    o = torch.as_tensor(obs, dtype=torch.float32).requires_grad_(True)
    a = torch.as_tensor(act, dtype=torch.float32).requires_grad_(True)
    o2 = torch.as_tensor(next_obs, dtype=torch.float32)
    with torch.enable_grad():
        r = agent.redistributor.score(o, a, o2)
        go, ga = torch.autograd.grad(r.sum(), (o, a))
    return (go * o).detach().numpy(), (ga * a).detach().numpy()


def summarize(episode: int, seed: int, grounded: np.ndarray, redistributed: np.ndarray | None) -> EpisodeSummary:
    g = np.asarray(grounded, np.float64)
    if redistributed is None:
        return EpisodeSummary(episode, seed, len(g), float(g.sum()), math.nan, math.nan, math.nan)
    p = np.asarray(redistributed, np.float64)
    return EpisodeSummary(episode, seed, len(g), float(g.sum()), float(p.sum()), pearson(p, g),
                          float(np.mean((p - g) ** 2)))


@dataclass
class EpisodeData:
    """A whole episode as arrays (the Figure A1 data, plus what the dashboard shows beside it)."""

    seed: int
    obs: np.ndarray
    action: np.ndarray
    next_obs: np.ndarray
    grounded: np.ndarray
    redistributed: np.ndarray | None
    summary: EpisodeSummary

    def to_dict(self) -> dict:
        return {"seed": self.seed, "grounded": self.grounded.tolist(),
                "redistributed": None if self.redistributed is None else self.redistributed.tolist(),
                "summary": self.summary.__dict__}


def episode(ckpt: Checkpoint, seed: int = 0, max_steps: int = 0, agent=None, env=None) -> EpisodeData:
    """One deterministic episode of the checkpoint's policy, as arrays: the data of Figure A1."""
    agent = agent or ckpt.agent()
    own = env is None
    env = env or open_env(ckpt)
    try:
        with single_thread():
            rows = list(steps(agent, env, seed, 0, max_steps))
    finally:
        if own:
            env.close()
    obs, act, nxt = (np.array([getattr(s, k) for s in rows], np.float32) for k in ("obs", "action", "next_obs"))
    grounded = np.array([s.grounded for s in rows], np.float64)
    pred = agent.predicted_reward(obs, act, nxt)
    pred = None if pred is None else pred.astype(np.float64)
    return EpisodeData(seed, obs, act, nxt, grounded, pred, summarize(0, seed, grounded, pred))




def comparable(ckpt: Checkpoint, other: Checkpoint) -> bool:
    """Whether ``other``'s reward model can score ``ckpt``'s episodes: the same env, with the same
    state and action spaces."""
    return (other.env.id, other.env.obs_dim, other.env.act_dim) == (ckpt.env.id, ckpt.env.obs_dim, ckpt.env.act_dim)


def check_comparable(ckpt: Checkpoint, others: list[Checkpoint]) -> None:
    """Refuse (one GrdVizError naming both files) a --compare checkpoint of another env."""
    for o in others:
        if not comparable(ckpt, o):
            raise GrdVizError(f"--compare {o.path}: trained on {o.env.id!r} ({o.env.obs_dim}/{o.env.act_dim} dims), "
                              f"not on {ckpt.env.id!r} ({ckpt.env.obs_dim}/{ckpt.env.act_dim}) like {ckpt.path}")


def rewards_of(others: list[Checkpoint], data: EpisodeData) -> dict[str, np.ndarray]:
    """Each other checkpoint's redistributed reward r~ on the same episode's (s, a, s'), by
    ``"<method> (seed <s>)"``; methods without a per-step reward model are left out."""
    out = {}
    for o in others:
        p = o.agent().predicted_reward(data.obs, data.action, data.next_obs)
        if p is not None:
            out[f"{o.method} (seed {o.config.seed})"] = p.astype(np.float64)
    return out


def frame_at(ckpt: Checkpoint, seed: int, t: int, width: int = 320, height: int = 240) -> np.ndarray:
    """The rendered frame at step ``t`` of the deterministic episode of ``seed``."""
    agent = ckpt.agent()
    env = open_env(ckpt, render=True, width=width, height=height)
    try:
        with single_thread():
            obs, _ = env.reset(seed=seed)
            for _ in range(t):
                obs, _, term, trunc, _ = env.step(agent.act(obs, deterministic=True))
                if term or trunc:
                    break
            return env.grd_viz_frames()
    finally:
        close_env(env)
