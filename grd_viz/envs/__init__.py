"""Environments: construction from an id, the episodic-return wrapper, what each dim physically is,
the true reward parents of the MuJoCo tasks, and the synthetic envs whose graph is known.

- ``make``       an env from its id (which ids may import a module), its spec, its first step probed.
- ``wrappers``   the episodic return: the delayed reward the learner sees.
- ``labels``     the label of every observation and action dim.
- ``truth``      the MuJoCo v5 tasks' reward parents by label.
- ``synthetic``  CausalChain and RandomMDP.
"""

import os

# MuJoCo picks its GL backend at import; offscreen on a machine with no display needs EGL. The one
# place grd-viz chooses it (when the user has not): every env, renderer and sweep trial reads it.
os.environ.setdefault("MUJOCO_GL", "egl")
