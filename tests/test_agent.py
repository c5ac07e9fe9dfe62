"""``Agent.update`` in Algorithm 1's order: SAC learns from the compact state and r~ of the
generative model as it was when the batch was sampled (lines 149-151), the model steps
(152-154), then SAC (155); acting afterwards uses c^{s->pi} of the model as it is now."""

import copy

import numpy as np
import pytest
import torch

from grd_viz.envs.make import describe, make_env
from grd_viz.learn.agent import Agent
from grd_viz.learn.buffer import ReplayBuffer

from .conftest import SYN, tiny_config


@pytest.mark.parametrize("method", ["grd", "rrd"])
def test_sac_gets_the_reward_and_mask_of_the_model_before_its_step(tmp_path, method):
    cfg = tiny_config(tmp_path, method=method)
    env = make_env(SYN)
    spec = describe(env, SYN, {})
    agent = Agent(cfg, spec)
    buf = ReplayBuffer(2000, spec.obs_dim, spec.act_dim)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(300):
        a = rng.uniform(spec.action_low, spec.action_high).astype(np.float32)
        nxt, ret, term, trunc, info = env.step(a)
        buf.add(obs, a, nxt, term, info["dense_reward"])
        if term or trunc:
            buf.end_episode(ret)
            nxt, _ = env.reset()
        obs = nxt
    red = agent.redistributor
    if method == "grd":  # logits near zero, so that one step flips some greedy edges
        with torch.no_grad():
            for p in red.causal.parameters():
                p.copy_(torch.randn_like(p) * 1e-4)

    before = copy.deepcopy(red)
    seen = {}

    def sac_update(obs, act, reward, next_obs, done):
        seen.update(obs=obs, reward=reward, next_obs=next_obs)
        return {"sac/reward": reward.mean()}  # SAC's metrics hold the mean reward it learned from

    agent.sac.update = sac_update
    sampling = np.random.default_rng(5)
    agent.update(buf, sampling)
    replay = np.random.default_rng(5)  # the same draws as inside update: the trajectories first
    buf.sample_trajectories(cfg.num_trajectories, replay)
    trans = buf.sample_transitions(cfg.batch_size, replay)
    mask_before = before.policy_mask()
    assert torch.equal(seen["reward"], before.train_reward(trans))
    assert not torch.allclose(seen["reward"], red.train_reward(trans))  # the model did step
    expect = trans.obs if mask_before is None else trans.obs * mask_before
    assert torch.equal(seen["obs"], expect)
    assert (agent.policy_mask is None) == (mask_before is None)
    if agent.policy_mask is not None:
        assert torch.equal(agent.policy_mask, red.policy_mask())  # acting: the model after the step


@pytest.mark.parametrize("method", ["sac-dense", "grd"])
def test_a_sampled_action_is_one_program_drawing_the_eager_actions_noise(tmp_path, method, capsys, monkeypatch):
    """For the trainer's agent (``compiled_acting``), while SAC's updates are compiled, a sampled
    action on the CPU is one compiled program (``sac_grads.act``): the eager action to float32
    rounding, from the same draws of torch's generator, with and without the policy's input mask
    (GRD's c^{s->pi}), in a copy of the agent too, and nothing run outside the program once it is
    steady. An agent that only acts acts eagerly. A compile that fails is said once and the action
    runs eagerly."""
    from torch.profiler import ProfilerActivity, profile

    from grd_viz.fast import sac_grads

    env = make_env(SYN)
    spec = describe(env, SYN, {})
    agent = Agent(tiny_config(tmp_path, method=method, compile=True), spec, compiled_acting=True)
    if method == "grd":  # a mask that drops some of the state
        agent.policy_mask = (torch.arange(spec.obs_dim) % 2).float()
    obs, _ = env.reset(seed=0)
    for i in range(4):
        obs = obs + 0.5 * i  # float64, as the env gives it
        torch.manual_seed(i)
        a_c = agent.act(obs)
        after_c = torch.get_rng_state()
        torch.manual_seed(i)
        a_e = agent.act_eager(obs)
        assert torch.equal(after_c, torch.get_rng_state()), "not the eager action's draws"
        assert a_c.dtype == a_e.dtype == np.float32 and a_c.shape == a_e.shape == (spec.act_dim,)
        np.testing.assert_allclose(a_c, a_e, rtol=1e-5, atol=1e-6)
    assert agent.sac.compiled
    with pytest.raises(ValueError, match=rf"an observation of shape \({spec.obs_dim + 1},\): the policy takes"):
        agent.act(np.zeros(spec.obs_dim + 1))
    assert agent.sac.compiled  # a wrong input is refused before the program, which stays compiled
    twin = copy.deepcopy(agent)  # its arrays and the program's views of them are its own
    torch.manual_seed(7)
    a_t = twin.act(obs - 1.0)
    torch.manual_seed(7)
    np.testing.assert_allclose(a_t, twin.act_eager(obs - 1.0), rtol=1e-5, atol=1e-6)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        agent.act(obs)
    top = [e.name for e in prof.events() if e.cpu_parent is None]
    assert sum("CompiledFxGraph" in n for n in top) == 1, top
    assert not [n for n in top if "::" in n], top  # no aten:: op outside the program
    assert not [n for n in top if "AOTDispatcher" in n], top  # called by dynamo's code itself (compiling.DIRECT)

    def fail(*a, **k):
        raise RuntimeError("no C++ compiler")
    only_acts = Agent(tiny_config(tmp_path, method=method, compile=True), spec)  # a loaded checkpoint's
    with monkeypatch.context() as m:
        m.setattr(sac_grads, "act", fail)
        assert only_acts.act(obs).shape == (spec.act_dim,)  # eagerly: no compile for an agent that only acts
    monkeypatch.setattr(sac_grads.ACTION, "cpp_wrapper", False)
    monkeypatch.setattr(sac_grads.ACTION, "compiled", lambda device="cpu": fail)
    broken = Agent(tiny_config(tmp_path, method=method, compile=True), spec, compiled_acting=True)
    torch.manual_seed(9)
    a_b = broken.act(obs)
    torch.manual_seed(9)
    np.testing.assert_allclose(a_b, broken.act_eager(obs), rtol=1e-5, atol=1e-6)
    broken.act(obs)
    assert not broken.sac.compiled
    assert capsys.readouterr().err.count("torch.compile of SAC's action failed (RuntimeError: no C++ compiler)") == 1
