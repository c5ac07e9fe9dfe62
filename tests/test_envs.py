import gymnasium as gym
import numpy as np
import pytest

from grd_viz.envs.labels import action_labels, observation_labels
from grd_viz.envs.make import check_spaces, describe, make_env
from grd_viz.envs.wrappers import EpisodicReturn
from grd_viz.errors import GrdVizError

from .conftest import SYN


def test_episodic_wrapper_delays_the_return():
    env = make_env(SYN, max_episode_steps=20)
    assert isinstance(env, EpisodicReturn)
    env.reset(seed=0)
    rewards, dense = [], []
    done = False
    while not done:
        _, r, term, trunc, info = env.step(env.action_space.sample())
        rewards.append(r), dense.append(info["dense_reward"])
        done = term or trunc
    assert len(rewards) == 20 and trunc
    assert all(r == 0.0 for r in rewards[:-1])
    assert np.isclose(rewards[-1], sum(dense)) and np.isclose(info["episode_return"], sum(dense))
    assert info["episode_length"] == 20
    # a new episode starts from zero again
    env.reset(seed=1)
    _, r, *_ = env.step(env.action_space.sample())
    assert r == 0.0


def test_episodic_wrapper_on_mujoco_terminates_with_the_sum():
    env = make_env("Hopper-v5")
    env.reset(seed=0)
    total, steps = 0.0, 0
    while True:
        _, r, term, trunc, info = env.step(env.action_space.high)  # falls over quickly
        total += info["dense_reward"]
        steps += 1
        if term or trunc:
            break
        assert r == 0.0
    assert term and steps < 1000 and np.isclose(r, total)


def test_halfcheetah_labels():
    env = gym.make("HalfCheetah-v5")
    obs = observation_labels(env)
    assert len(obs) == 17
    assert obs[:3] == ["rootz position", "rooty angle", "bthigh angle"]
    assert obs[8:11] == ["rootx velocity", "rootz velocity", "rooty angular velocity"]
    assert obs[-1] == "ffoot angular velocity"
    assert action_labels(env) == [f"{j} torque" for j in ("bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")]
    # honours exclude_current_positions_from_observation
    full = observation_labels(gym.make("HalfCheetah-v5", exclude_current_positions_from_observation=False))
    assert len(full) == 18 and full[0] == "rootx position"


@pytest.mark.parametrize("env_id", ["Hopper-v5", "Walker2d-v5", "Ant-v5", "Swimmer-v5", "Reacher-v5", "Humanoid-v5"])
def test_mujoco_labels_cover_every_dimension(env_id):
    env = gym.make(env_id)
    obs, act = observation_labels(env), action_labels(env)
    assert len(obs) == env.observation_space.shape[0] and len(act) == env.action_space.shape[0]
    assert not any(l.startswith("s") and l[1:].isdigit() for l in obs), "fell back to s0..sN"
    assert len(set(obs)) == len(obs)


def test_ant_contact_forces_follow_the_setting():
    with_cf = observation_labels(gym.make("Ant-v5"))
    without = observation_labels(gym.make("Ant-v5", include_cfrc_ext_in_observation=False))
    assert len(with_cf) == 105 and len(without) == 27
    assert with_cf[:27] == without and "contact force" in with_cf[-1]


def test_fallback_and_own_labels():
    pend = gym.make("Pendulum-v1")
    assert observation_labels(pend) == ["s0", "s1", "s2"] and action_labels(pend) == ["a0"]
    spec = describe(make_env(SYN), SYN, {})
    assert spec.obs_labels == [f"x{i}" for i in range(6)] and spec.act_labels == ["u0", "u1", "u2"]
    assert spec.max_episode_steps == 50 and spec.true_masks["s2r"] == [0, 1, 0, 1, 0, 0]


def test_module_colon_ids_register_on_import():
    env = make_env("grd_viz.envs.synthetic:grd_viz/CausalChain-v0")
    assert env.observation_space.shape == (6,)


@pytest.mark.parametrize("env_id, trust, words", [
    ("NoSuchEnv-v0", False, "not available"),
    ("no_such_module_xyz:Foo-v0", False, "pass --env-module no_such_module_xyz"),  # never imported unasked
    ("no_such_module_xyz:Foo-v0", True, "not installed"),
    ("CartPole-v1", False, "Box action space"),
])
def test_bad_envs_give_one_line_errors(env_id, trust, words, monkeypatch):
    from grd_viz.envs import make

    monkeypatch.setattr(make, "_TRUSTED_MODULES", {"no_such_module_xyz"} if trust else set())
    with pytest.raises(GrdVizError) as e:
        make_env(env_id)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_space_mismatch_names_both():
    env = make_env(SYN)
    with pytest.raises(GrdVizError, match="17 observation / 6 action.*6 / 3"):
        check_spaces(env, 17, 6, "HalfCheetah-v5", "ckpt.pt")


def test_mujoco_warnings_go_through_python_warnings_and_leave_no_log_file(tmp_path, monkeypatch, capsys):
    """MuJoCo's C warnings (gymnasium's HalfCheetah XML sets an attribute MuJoCo 4 deprecates) come
    as MujocoWarning, not printed on every env made nor written to MUJOCO_LOG.TXT in the working
    folder; with warnings turned into errors they are printed, since an exception must not cross
    MuJoCo's C code (it aborts the process)."""
    import warnings

    import mujoco

    from grd_viz.envs.make import MujocoWarning

    monkeypatch.chdir(tmp_path)
    make_env("HalfCheetah-v5").close()
    handler = mujoco.get_mju_user_warning()
    assert handler is not None
    with pytest.warns(MujocoWarning, match="a test warning"):
        handler("a test warning\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        handler("another test warning")
    assert "MuJoCo warning: another test warning" in capsys.readouterr().err
    make_env("HalfCheetah-v5").close()
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_random_mdp_law_of_a_state_given_the_others_is_the_regression_on_every_other_input():
    """RandomMDPEnv.states_given_others is exact: on many short episodes with actions that do not
    read the state, least squares of x_j(t) on the other dims' whole trajectories and every action
    predicts what it gives, and its variance is the residual's."""
    from grd_viz.envs.synthetic import RandomMDPEnv

    env = RandomMDPEnv(structure_seed=3, state_dims=4, action_dims=2)
    rng = np.random.default_rng(0)
    E, T, d, j = 40_000, 4, 4, 1
    obs, act = np.zeros((E, T, d)), rng.uniform(-1.2, 1.2, (E, T, 2))  # beyond +-1: the env clips
    s = rng.normal(0, 0.5, (E, d))
    for t in range(T):
        obs[:, t] = s
        s = s @ env._A.T + np.clip(act[:, t], -1, 1) @ env._B.T + env.noise * rng.normal(size=(E, d))
    mean, var = env.states_given_others(obs, act, [j])[j]
    X = np.concatenate([np.delete(obs, j, axis=2).reshape(E, -1), np.clip(act, -1, 1).reshape(E, -1),
                        np.ones((E, 1))], 1)
    for t in range(T):
        y = obs[:, t, j]
        fit = X @ np.linalg.lstsq(X, y, rcond=None)[0]
        assert np.sqrt(np.mean((fit - mean[:, t]) ** 2)) < 0.05 * np.sqrt(var[t])
        assert np.var(y - mean[:, t]) == pytest.approx(var[t], rel=0.03)
        assert np.var(y - fit) <= np.var(y - mean[:, t]) * 1.001  # in sample, least squares is the best line
    assert 0 < var.min() < np.var(obs[:, :, j], 0).min()  # the others tell much of x_j, not all
    # the law is Gaussian: a nonlinear function's conditional mean is its mean under it (a tanh term
    # by Gauss-Hermite, as bench/evidence.py's exact shares take it), so what is left of tanh(2 x_j)
    # after it is unpredictable from the others, here from that mean's bins
    nodes, weights = np.polynomial.hermite_e.hermegauss(48)
    fit = np.tanh(2 * (mean[..., None] + np.sqrt(var)[:, None] * nodes)) @ (weights / weights.sum())
    left = np.tanh(2 * obs[:, :, j]) - fit
    edges = np.quantile(mean, np.linspace(0, 1, 11))
    for lo, hi in zip(edges[:-1], edges[1:]):
        cell = left[(mean >= lo) & (mean <= hi)]
        assert abs(cell.mean()) < 4 * cell.std() / np.sqrt(len(cell))
