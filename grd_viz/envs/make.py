"""Build any gymnasium env with Box spaces, wrapped for the delayed-reward setting."""

from __future__ import annotations

import importlib
import re
import sys
import warnings
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from grd_viz.envs.labels import action_labels, observation_labels
from grd_viz.envs.wrappers import EpisodicReturn
from grd_viz.errors import GrdVizError


@dataclass
class EnvSpec:
    """What a checkpoint records about its env, and what a loaded one is checked against."""

    id: str
    kwargs: dict[str, Any]
    max_episode_steps: int
    obs_dim: int
    act_dim: int
    action_low: list[float]
    action_high: list[float]
    obs_labels: list[str]
    act_labels: list[str]
    true_masks: dict[str, list] | None = field(default=None)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class MujocoWarning(UserWarning):
    """A warning of MuJoCo's C library (e.g. a deprecated XML attribute in an env's model)."""


# gymnasium's own HalfCheetah, Hopper and Walker2d XML set a compiler attribute MuJoCo 4 deprecates:
# nothing a user of grd-viz can act on, so it is not printed by every command
warnings.filterwarnings("ignore", message=r"compiler attribute 'settotalmass' is deprecated", category=MujocoWarning)


def _route_mujoco_warnings() -> None:
    """Send MuJoCo's C-level warnings through Python's ``warnings`` (once per message, and
    filterable) instead of its default handler, which prints one on every env made (gymnasium's
    HalfCheetah XML sets a compiler attribute MuJoCo 4 deprecates) and writes MUJOCO_LOG.TXT
    into the working folder. A handler someone else installed is left alone."""
    try:
        import mujoco
    except Exception:  # not installed, or it cannot start (a bad MUJOCO_GL): gym.make says why below
        return
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_mujoco_warning)


def _mujoco_warning(msg) -> None:
    text = str(msg).strip()
    try:
        warnings.warn(text, MujocoWarning, stacklevel=2)
    except Exception:  # warnings made errors (-W error): an exception must not cross MuJoCo's C code
        print(f"MuJoCo warning: {text}", file=sys.stderr)


#: Modules that ``module:Env-vN`` ids may import: named by the user (``--env-module``, or the env
#: typed on the command line), never by a file. See :func:`trust_env_module`.
_TRUSTED_MODULES: set[str] = set()


def trust_env_module(name: str) -> None:
    """Let ``module:Env-vN`` ids with this module import it (an explicit choice of the user's)."""
    if not name or not all(part.isidentifier() for part in name.split(".")):
        raise GrdVizError(f"--env-module {name!r} is not a Python module name (like my_envs or pkg.envs)")
    _TRUSTED_MODULES.add(name)


def env_module(env_id: str) -> str | None:
    """The module part of a ``module:Env-vN`` id, or None for a plain registered id."""
    return env_id.split(":", 1)[0] if ":" in env_id else None


def _ensure_registered(env_id: str) -> None:
    """An id never imports a module on its own account: it may name a registered env, one of
    grd_viz's own envs (registered by importing grd_viz.envs.synthetic), or ``module:Env-vN``
    where the user trusted ``module`` (or it is imported already, so importing it runs nothing).
    Checkpoints store the id, so an id read from a file could otherwise run any module on the
    import path (gymnasium's ``make`` imports the part before ':')."""
    if env_id.startswith("grd_viz/"):
        importlib.import_module("grd_viz.envs.synthetic")
    module = env_module(env_id)
    if module is not None and module not in sys.modules and module not in _TRUSTED_MODULES:
        raise GrdVizError(f"environment {env_id!r} needs its module {module!r} imported, which grd-viz does not "
                          f"do for an id it did not get from you: pass --env-module {module} if you trust it")


def probe_env(env: gym.Env, env_id: str, kwargs: dict[str, Any]) -> None:
    """Reset and step the env once with the middle of its action space, so that an env that
    cannot run (a kwarg of the wrong type, a broken reward) fails here, in one line, before a
    run writes anything; the caller resets it again before use."""
    try:
        env.reset(seed=0)
        mid = ((env.action_space.low + env.action_space.high) / 2).astype(env.action_space.dtype)
        _, reward, *_ = env.step(mid)
        float(reward)
    except GrdVizError:
        raise
    except Exception as e:  # noqa: BLE001 - whatever the env raises, one line naming it
        what = f" with {kwargs}" if kwargs else ""
        first = str(e).splitlines()[0] if str(e) else ""
        raise GrdVizError(f"environment {env_id!r}{what} fails its first step ({type(e).__name__}: {first}): "
                          f"check its kwargs") from None


def make_env(env_id: str, kwargs: dict[str, Any] | None = None, max_episode_steps: int = 0,
             render_mode: str | None = None, episodic: bool = True, **render_kwargs) -> gym.Env:
    """``gymnasium.make`` with a clear one-line error, a time limit and the episodic wrapper.

    ``module:Env-vN`` ids import ``module`` first (gymnasium's own convention), so envs that
    register themselves on import work, but only for a module the user trusted
    (:func:`trust_env_module`) or one already imported. ``max_episode_steps=0`` keeps the env's
    own limit.
    """
    kwargs = dict(kwargs or {})
    _ensure_registered(env_id)
    _route_mujoco_warnings()
    make_kwargs: dict[str, Any] = dict(kwargs)
    if max_episode_steps:
        make_kwargs["max_episode_steps"] = max_episode_steps
    if render_mode is not None:
        make_kwargs["render_mode"] = render_mode
    make_kwargs.update(render_kwargs)
    try:
        env = gym.make(env_id, **make_kwargs)
    except ModuleNotFoundError as e:
        missing = e.name or env_module(env_id) or "?"
        raise GrdVizError(f"environment {env_id!r}: module {missing!r} is not installed "
                          f"(install it, or check the part before ':')") from None
    except gym.error.Error as e:
        raise GrdVizError(f"environment {env_id!r} is not available: {str(e).splitlines()[0]}") from None
    except TypeError as e:
        raise GrdVizError(f"environment {env_id!r} refused its arguments {kwargs}: {e}") from None
    except Exception as e:  # a broken env constructor: name it, do not dump its traceback
        if "MUJOCO_GL" in str(e):
            raise GrdVizError(f"MuJoCo cannot start its renderer ({str(e).splitlines()[0]}): set MUJOCO_GL=egl "
                              f"(or osmesa) for offscreen rendering, or unset it") from None
        raise GrdVizError(f"environment {env_id!r} failed to start: {type(e).__name__}: {e}") from None
    if not isinstance(env.observation_space, gym.spaces.Box) or len(env.observation_space.shape) != 1:
        env.close()
        raise GrdVizError(f"environment {env_id!r}: grd-viz needs a flat Box observation space, "
                          f"got {env.observation_space}")
    if not isinstance(env.action_space, gym.spaces.Box) or len(env.action_space.shape) != 1:
        env.close()
        raise GrdVizError(f"environment {env_id!r}: grd-viz needs a flat Box action space, got {env.action_space}")
    if not np.all(np.isfinite(env.action_space.low)) or not np.all(np.isfinite(env.action_space.high)):
        env.close()
        raise GrdVizError(f"environment {env_id!r}: the action space must be bounded, got {env.action_space}")
    if env.spec is None or env.spec.max_episode_steps is None:
        env = gym.wrappers.TimeLimit(env, max_episode_steps=1000)  # the paper's cut
    return EpisodicReturn(env) if episodic else env


def episode_limit(env: gym.Env) -> int:
    """The effective episode cut of a made env."""
    e = env
    while isinstance(e, gym.Wrapper):
        if isinstance(e, gym.wrappers.TimeLimit):
            return int(e._max_episode_steps)
        e = e.env
    return int(env.spec.max_episode_steps)


#: Env kwargs that choose what the observation shows and leave the reward as registered: the label
#: truth (grd_viz.envs.truth) still holds, over the dims that are shown.
OBSERVATION_KWARGS = frozenset({"include_cfrc_ext_in_observation"})


def describe(env: gym.Env, env_id: str, kwargs: dict[str, Any]) -> EnvSpec:
    """The EnvSpec of a made env: dims, bounds, labels, and true masks if the env knows them."""
    true = getattr(env.unwrapped, "true_masks", None)
    if callable(true):
        true = {k: np.asarray(v).astype(int).tolist() for k, v in true().items()}
    elif set(kwargs) <= OBSERVATION_KWARGS and re.fullmatch(r"[A-Za-z0-9]+-v5", env_id):  # a v5 task's own reward
        from grd_viz.config import task_name
        from grd_viz.envs.truth import true_reward_parents

        found = true_reward_parents(task_name(env_id), observation_labels(env), action_labels(env))
        true = None if found is None else {k: v.astype(int).tolist() for k, v in found.items()}
    return EnvSpec(
        id=env_id, kwargs=dict(kwargs), max_episode_steps=episode_limit(env),
        obs_dim=int(env.observation_space.shape[0]), act_dim=int(env.action_space.shape[0]),
        action_low=[float(x) for x in env.action_space.low],
        action_high=[float(x) for x in env.action_space.high],
        obs_labels=observation_labels(env), act_labels=action_labels(env),
        true_masks=true,
    )


def check_spaces(env: gym.Env, obs_dim: int, act_dim: int, env_id: str, source: str) -> None:
    """Refuse an env whose spaces differ from what a checkpoint was trained on (SB3-style)."""
    got_o, got_a = env.observation_space.shape[0], env.action_space.shape[0]
    if (got_o, got_a) != (obs_dim, act_dim):
        raise GrdVizError(
            f"{source} was trained on {env_id!r} with {obs_dim} observation / {act_dim} action dims, "
            f"but this env has {got_o} / {got_a}: use the env and env kwargs it was trained with")
