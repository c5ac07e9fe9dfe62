"""SAC's update (one backward for J_pi + J_alpha, one fused Adam call for actor and temperature)
is the textbook sequence of three losses, three backwards and three Adam steps, bit for bit."""

import copy

import numpy as np
import torch

from grd_viz.config import TrainConfig
from grd_viz.losses import actor_loss, alpha_loss, critic_loss
from grd_viz.sac import SAC


def textbook_update(s: SAC, obs, act, reward, next_obs, done):
    """CleanRL's / Stable-Baselines3's order: critic step, then actor step on the updated critic,
    then the temperature, each with its own backward and ``optimizer.step()``."""
    alpha = s.log_alpha.detach().exp()
    with torch.no_grad():
        next_act, next_logp = s.actor.sample(next_obs)
        next_q = s.critic_target(next_obs, next_act)
    l_q, _ = critic_loss(s.critic(obs, act), reward, done, next_q, next_logp, alpha, s.gamma)
    s.opt_critic.zero_grad()
    l_q.backward()
    s.opt_critic.step()
    pi, logp = s.actor.sample(obs)
    l_pi, _ = actor_loss(s.critic(obs, pi), logp, alpha)
    s.opt_actor.zero_grad()
    l_pi.backward()
    s.opt_actor.step()
    l_a, _ = alpha_loss(s.log_alpha, logp, s.target_entropy)
    s.opt_alpha.zero_grad()
    l_a.backward()
    s.opt_alpha.step()
    with torch.no_grad():
        for t, p in zip(s.critic_target.parameters(), s.critic.parameters()):
            t.lerp_(p, s.tau)


def test_sac_update_is_the_textbook_sequence_bit_for_bit():
    torch.manual_seed(0)
    cfg = TrainConfig(env="HalfCheetah-v5", method="sac-dense", progress=False, hidden=32)
    fast = SAC(5, 2, -np.ones(2), np.ones(2), cfg)
    ref = copy.deepcopy(fast)
    for step in range(4):
        gen = torch.Generator().manual_seed(step)
        batch = (torch.randn(64, 5, generator=gen), torch.rand(64, 2, generator=gen) * 2 - 1,
                 torch.randn(64, generator=gen), torch.randn(64, 5, generator=gen), (torch.rand(64, generator=gen) < 0.1).float())
        torch.manual_seed(100 + step)
        metrics = fast.update(*batch)
        torch.manual_seed(100 + step)
        textbook_update(ref, *batch)
    for (name, a), b in zip(fast.state_dict().items(), ref.state_dict().values()):
        assert torch.equal(a, b), name
    for k, o in fast.optimizers().items():
        sa, sb = o.state_dict()["state"], ref.optimizers()[k].state_dict()["state"]
        assert sa.keys() == sb.keys() and all(torch.equal(sa[i][f], sb[i][f]) for i in sa for f in sa[i])
    assert {"loss/critic", "loss/actor", "loss/alpha", "sac/alpha"} <= set(metrics)
    assert all(p.requires_grad for p in fast.critic.parameters())
