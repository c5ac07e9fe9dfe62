"""Environments: construction from an id, the episodic-return wrapper, labels, the synthetic env."""

import os

# MuJoCo picks its GL backend at import; offscreen on a machine with no display needs EGL. The one
# place grd-viz chooses it (when the user has not): every env, renderer and sweep trial reads it.
os.environ.setdefault("MUJOCO_GL", "egl")

from grd_viz.envs.make import EnvSpec, check_spaces, make_env  # noqa: E402
from grd_viz.envs.wrappers import EpisodicReturn  # noqa: E402

__all__ = ["EnvSpec", "EpisodicReturn", "check_spaces", "make_env"]
