"""The true reward parents of the MuJoCo v5 tasks the paper uses, by observation label.

Read off each env's reward function in gymnasium's source (``_get_rew`` and what it calls):

- **forward reward**: the root's x velocity over the step (``rootx velocity`` / ``root x velocity``);
- **healthy reward** (Hopper, Walker2d, Ant): the root's height, and for Hopper and Walker2d its
  pitch angle, each against the env's healthy range;
- **control cost**: the square of every action, so every actuator is a parent;
- **contact cost** (Ant): the squared external contact forces of every body, which the v5
  observation holds (``include_cfrc_ext_in_observation``, on by default).

Hopper's healthy test also bounds every other state entry by +-100; in motion those bounds never
bind, so no reward varies with them and they are not counted. The synthetic env knows its own true
masks (``CausalChainEnv.true_masks``). :func:`true_reward_parents` returns the s->r and a->r masks
of a made env, or None where grd-viz does not know the truth. The truth holds for the env as
registered: ``describe`` records it only for a v5 id made without env kwargs other than those that
choose what the observation shows (``make.OBSERVATION_KWARGS``: Ant without its contact forces keeps
its reward, whose contact cost then reads dims the observation leaves out); a kwarg such as
``ctrl_cost_weight=0`` changes the reward's parents.
"""

from __future__ import annotations

import numpy as np

#: task -> (state labels, or label suffixes ending in '*' for a whole block), "all" actions or labels
REWARD_PARENTS: dict[str, tuple[tuple[str, ...], str | tuple[str, ...]]] = {
    "HalfCheetah": (("rootx velocity",), "all"),
    "Hopper": (("rootx velocity", "rootz position", "rooty angle"), "all"),
    "Walker2d": (("rootx velocity", "rootz position", "rooty angle"), "all"),
    "Ant": (("root x velocity", "root z position", "* contact torque x", "* contact torque y", "* contact torque z",
             "* contact force x", "* contact force y", "* contact force z"), "all"),
}


def _matches(label: str, pattern: str) -> bool:
    return label.endswith(pattern[1:]) if pattern.startswith("*") else label == pattern


def true_reward_parents(task: str, obs_labels: list[str], act_labels: list[str]) -> dict[str, np.ndarray] | None:
    """{"s2r": (d_s,), "a2r": (d_a,)} 0/1 masks of the true reward parents, or None for a task
    without a known truth. Every listed label must be in the env's labels (else ValueError: the
    env's observation is not the one the truth was written for)."""
    if task not in REWARD_PARENTS:
        return None
    states, actions = REWARD_PARENTS[task]
    s2r = np.zeros(len(obs_labels))
    for pattern in states:
        hit = [i for i, label in enumerate(obs_labels) if _matches(label, pattern)]
        if not hit and not pattern.startswith("*"):  # a block ('*') may be left out of the observation
            raise ValueError(f"{task}: reward parent {pattern!r} is not among the observation's labels")
        s2r[hit] = 1
    if actions == "all":
        a2r = np.ones(len(act_labels))
    else:
        a2r = np.array([1.0 if label in actions else 0.0 for label in act_labels])
    return {"s2r": s2r, "a2r": a2r}
