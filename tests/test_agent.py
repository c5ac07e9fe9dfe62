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
        return {}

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
