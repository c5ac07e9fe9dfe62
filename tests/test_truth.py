"""The true reward parents of the MuJoCo v5 tasks, checked against the envs themselves: on random
rollouts each reward term gymnasium reports is recomputed from the truth's dims alone."""

import numpy as np
import pytest

from grd_viz.config import task_name
from grd_viz.envs.make import describe, make_env
from grd_viz.envs.truth import REWARD_PARENTS, true_reward_parents

TASKS = ["HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Ant-v5"]


def rollout(env_id, steps=300, seed=0):
    env = make_env(env_id, episodic=False)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    rows = []
    for _ in range(steps):
        a = rng.uniform(env.action_space.low, env.action_space.high)
        nxt, r, term, trunc, info = env.step(a)
        rows.append((obs, a, nxt, r, info))
        obs = env.reset()[0] if term or trunc else nxt
    return env, rows


@pytest.mark.parametrize("env_id", TASKS)
def test_each_reward_term_is_a_function_of_the_true_parents(env_id):
    env, rows = rollout(env_id)
    spec = describe(env, env_id, {})
    truth = true_reward_parents(task_name(env_id), spec.obs_labels, spec.act_labels)
    assert spec.true_masks == {k: v.astype(int).tolist() for k, v in truth.items()}
    u = env.unwrapped
    s_par = [spec.obs_labels[i] for i in np.flatnonzero(truth["s2r"])]
    idx = {label: spec.obs_labels.index(label) for label in s_par}
    assert truth["a2r"].all()  # the control cost squares every action:
    for _, a, _, _, info in rows:
        assert info["reward_ctrl"] == pytest.approx(-u._ctrl_cost_weight * np.sum(np.square(a)), rel=1e-9)
    a = np.array([r[1] for r in rows])
    for k in range(a.shape[1]):  # and each actuator's share is not negligible
        assert np.mean(a[:, k] ** 2) * u._ctrl_cost_weight > 1e-3 * np.mean([-r[4]["reward_ctrl"] for r in rows])
    # the forward term: the root's x velocity over the step, against the velocity dim of s_{t+1}
    vel = next(label for label in s_par if "velocity" in label and "x" in label.split()[-2])
    fwd = np.array([r[4]["x_velocity"] for r in rows])
    assert np.corrcoef(fwd, [r[2][idx[vel]] for r in rows])[0, 1] > 0.9
    if "reward_survive" in rows[0][4]:  # healthy: the root's height (and pitch) in range, from s_{t+1}
        z = next(label for label in s_par if label.endswith("z position"))
        zlo, zhi = u._healthy_z_range
        for _, _, nxt, _, info in rows:
            ok = zlo <= nxt[idx[z]] <= zhi if env_id == "Ant-v5" else zlo < nxt[idx[z]] < zhi
            if env_id != "Ant-v5":
                alo, ahi = u._healthy_angle_range
                ok = ok and alo < nxt[idx["rooty angle"]] < ahi
            assert (info["reward_survive"] > 0) == ok
    if env_id == "Ant-v5":  # the contact cost: every body's external contact forces, as observed
        contact = [i for i, label in enumerate(spec.obs_labels) if " contact " in label]
        assert set(contact) <= set(np.flatnonzero(truth["s2r"])) and len(contact) == 6 * (u.model.nbody - 1)
        for _, _, nxt, _, info in rows:
            assert info["reward_contact"] == pytest.approx(-u._contact_cost_weight * np.sum(nxt[contact] ** 2),
                                                           rel=1e-6, abs=1e-12)
    env.close()


def test_the_truth_is_recorded_for_the_registered_envs_only():
    for env_id in TASKS:
        assert task_name(env_id) in REWARD_PARENTS
    env = make_env("HalfCheetah-v5", {"ctrl_cost_weight": 0.0})
    assert describe(env, "HalfCheetah-v5", {"ctrl_cost_weight": 0.0}).true_masks is None  # its reward differs
    env = make_env("Swimmer-v5")
    assert describe(env, "Swimmer-v5", {}).true_masks is None  # no truth written for it
    with pytest.raises(ValueError, match="not among the observation's labels"):
        true_reward_parents("HalfCheetah", ["s0", "s1"], ["a0"])


def test_ant_without_its_contact_forces_keeps_its_truth_over_the_dims_it_shows():
    """The kwarg only narrows the observation: the reward is the registered one, its contact cost
    read from dims the observation leaves out, so the observed parents are the root's height and
    forward velocity and every actuator."""
    kw = {"include_cfrc_ext_in_observation": False}
    env = make_env("Ant-v5", kw)
    spec = describe(env, "Ant-v5", kw)
    parents = [label for label, m in zip(spec.obs_labels, spec.true_masks["s2r"]) if m]
    assert spec.obs_dim == 27 and parents == ["root z position", "root x velocity"]
    assert spec.true_masks["a2r"] == [1] * 8
    env.close()
