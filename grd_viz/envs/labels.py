"""What each observation and action dimension physically is.

For MuJoCo envs the labels come from the model: which joint each ``qpos``/``qvel`` entry belongs to
and which quantity it is (a hinge's angle or angular velocity, a slide's position or velocity, a
free joint's axis), following each gymnasium v5 env's ``_get_obs`` layout and its
exclude-current-positions / include-* settings. Elsewhere: ``s0..sN`` and ``a0..aM``, unless the
env offers ``observation_labels`` / ``action_labels`` itself.
"""

from __future__ import annotations

import gymnasium as gym

_AX = ("x", "y", "z")


def _names(model, objtype, count: int, prefix: str) -> list[str]:
    import mujoco

    out = []
    for i in range(count):
        name = mujoco.mj_id2name(model, objtype, i)
        out.append(name if name else f"{prefix}{i}")
    return out


def _qpos_qvel_labels(model) -> tuple[list[str], list[str]]:
    import mujoco

    qpos = [""] * model.nq
    qvel = [""] * model.nv
    names = _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt, "joint")
    for j, name in enumerate(names):
        kind, pa, va = int(model.jnt_type[j]), int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            qpos[pa:pa + 7] = [f"{name} {a} position" for a in _AX] + [f"{name} quat {c}" for c in "wxyz"]
            qvel[va:va + 6] = [f"{name} {a} velocity" for a in _AX] + [f"{name} {a} angular velocity" for a in _AX]
        elif kind == mujoco.mjtJoint.mjJNT_BALL:
            qpos[pa:pa + 4] = [f"{name} quat {c}" for c in "wxyz"]
            qvel[va:va + 3] = [f"{name} {a} angular velocity" for a in _AX]
        elif kind == mujoco.mjtJoint.mjJNT_SLIDE:
            qpos[pa], qvel[va] = f"{name} position", f"{name} velocity"
        else:  # hinge
            qpos[pa], qvel[va] = f"{name} angle", f"{name} angular velocity"
    return qpos, qvel


def _body_blocks(model, what: str) -> list[str]:
    import mujoco

    bodies = _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody, "body")[1:]  # no worldbody
    if what == "cfrc_ext":
        parts = [f"contact torque {a}" for a in _AX] + [f"contact force {a}" for a in _AX]
    elif what == "cvel":
        parts = [f"com angular velocity {a}" for a in _AX] + [f"com velocity {a}" for a in _AX]
    else:  # cinert: inertia (xx yy zz xy xz yz), mass * com offset (x y z), mass
        parts = ["inertia xx", "inertia yy", "inertia zz", "inertia xy", "inertia xz", "inertia yz",
                 "mass*com x", "mass*com y", "mass*com z", "mass"]
    return [f"{b} {p}" for b in bodies for p in parts]


def _mujoco_obs_labels(env: gym.Env) -> list[str] | None:
    import mujoco

    u = env.unwrapped
    model = getattr(u, "model", None)
    if model is None or not hasattr(model, "nq"):
        return None
    qpos, qvel = _qpos_qvel_labels(model)
    cls = type(u).__name__
    exclude = bool(getattr(u, "_exclude_current_positions_from_observation", False))
    if cls in ("HalfCheetahEnv", "HopperEnv", "Walker2dEnv"):
        return (qpos[1:] if exclude else qpos) + qvel
    if cls == "SwimmerEnv":
        return (qpos[2:] if exclude else qpos) + qvel
    if cls == "AntEnv":
        out = (qpos[2:] if exclude else qpos) + qvel
        if getattr(u, "_include_cfrc_ext_in_observation", False):
            out += _body_blocks(model, "cfrc_ext")
        return out
    if cls in ("HumanoidEnv", "HumanoidStandupEnv"):
        out = (qpos[2:] if exclude else qpos) + qvel
        if getattr(u, "_include_cinert_in_observation", False):
            out += _body_blocks(model, "cinert")
        if getattr(u, "_include_cvel_in_observation", False):
            out += _body_blocks(model, "cvel")
        if getattr(u, "_include_qfrc_actuator_in_observation", False):
            joints = _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt, "joint")
            out += [f"{joints[int(model.dof_jntid[d])]} actuator force" for d in range(6, model.nv)]
        if getattr(u, "_include_cfrc_ext_in_observation", False):
            out += _body_blocks(model, "cfrc_ext")
        return out
    if cls == "ReacherEnv":
        j = [q.rsplit(" ", 1)[0] for q in qpos[:2]]
        return ([f"cos {n} angle" for n in j] + [f"sin {n} angle" for n in j] + qpos[2:]
                + qvel[:2] + ["fingertip-target x", "fingertip-target y"])
    # Any other MuJoCo env that observes (part of) qpos then qvel.
    n = env.observation_space.shape[0]
    for skip in (0, 1, 2):
        if n == model.nq - skip + model.nv:
            return qpos[skip:] + qvel
    return None


def observation_labels(env: gym.Env) -> list[str]:
    n = int(env.observation_space.shape[0])
    own = getattr(env.unwrapped, "observation_labels", None)
    labels = list(own) if own is not None else _mujoco_obs_labels(env)
    if labels is None or len(labels) != n:
        return [f"s{i}" for i in range(n)]
    return labels


def action_labels(env: gym.Env) -> list[str]:
    n = int(env.action_space.shape[0])
    own = getattr(env.unwrapped, "action_labels", None)
    if own is not None and len(own) == n:
        return list(own)
    model = getattr(env.unwrapped, "model", None)
    if model is not None and getattr(model, "nu", -1) == n:
        import mujoco

        names = _names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu, "")
        joints = _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt, "joint")
        for i, name in enumerate(names):  # unnamed actuator: name it by the joint it drives
            if name == str(i):
                joint_driven = int(model.actuator_trntype[i]) == mujoco.mjtTrn.mjTRN_JOINT
                names[i] = joints[int(model.actuator_trnid[i, 0])] if joint_driven else f"actuator{i}"
        motor = [int(model.actuator_gaintype[i]) == 0 and int(model.actuator_biastype[i]) == 0 for i in range(n)]
        return [f"{name} torque" if m else f"{name} control" for name, m in zip(names, motor)]
    return [f"a{i}" for i in range(n)]


#: Physical quantities in the labels above, most specific first, with their units.
_UNITS = (("angular velocity", "angular velocity (rad/s)"), ("velocity", "velocity (m/s)"), ("angle", "angle (rad)"),
          ("position", "position (m)"), ("quat", "orientation (quaternion)"), ("contact torque",
                                                                               "contact torque (N m)"),
          ("contact force", "contact force (N)"), ("torque", "torque (control)"), ("control", "control"))


def quantity(label: str) -> str:
    """The physical quantity (and unit) a label names, for grouping dims that share an axis; labels
    without one (``x0``, ``s3``) are ``value``."""
    for key, name in _UNITS:
        if key in label:
            return name
    return "value"


def by_quantity(labels: list[str], indices) -> dict[str, list[int]]:
    """``indices`` grouped by the quantity of their labels, in first-seen order."""
    out: dict[str, list[int]] = {}
    for i in indices:
        out.setdefault(quantity(labels[i]), []).append(int(i))
    return out
