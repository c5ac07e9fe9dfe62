"""Soft Actor-Critic on the redistributed reward and the compact state (Eq. 8).

The losses are the pure functions of grd_viz.model.losses; this module owns the networks, the three
optimizers and the Polyak-averaged target critics. ``SAC.update`` runs the update with the
hand-written gradients of :mod:`grd_viz.fast.sac_grads` (faster at SAC's sizes: ``bench/throughput.py``);
``SAC.update_autograd`` is the same update through autograd and the loss functions, the reference
it is tested against. ``grd_viz.fast.compiling.HAND_GRADS = False`` makes ``update`` take the reference. With
``TrainConfig.compile`` (the default) the hand-written update runs through ``torch.compile``.
"""

from __future__ import annotations

import copy
import math

import torch
from torch import nn

from grd_viz.config import TrainConfig
from grd_viz.fast import compiling, sac_grads
from grd_viz.fast.optim import adam_step, zero_grad
from grd_viz.learn.adam import LazyAdam
from grd_viz.model.losses import actor_loss, alpha_loss, critic_loss
from grd_viz.model.networks import Actor, TwinCritic


class SAC(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, low, high, cfg: TrainConfig):
        super().__init__()
        self.gamma, self.tau = cfg.gamma, cfg.tau
        self.target_entropy = -float(act_dim)
        self.actor = Actor(obs_dim, act_dim, cfg.hidden, low, high)
        self.critic = TwinCritic(obs_dim, act_dim, cfg.hidden)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(math.log(cfg.init_alpha)))  # no tensor arithmetic (a meta build)
        self.adams = {"actor": LazyAdam([{"params": list(self.actor.parameters())}], cfg.lr),
                      "critic": LazyAdam([{"params": list(self.critic.parameters())}], cfg.lr),
                      "alpha": LazyAdam([{"params": [self.log_alpha]}], cfg.lr)}
        self.compiled = cfg.compile  # update through torch.compile (sac_grads turns it off if that fails)

    def update(self, obs, act, reward, next_obs, done) -> dict[str, torch.Tensor]:
        """One update of the critics, the actor and the temperature, then the target critics."""
        if compiling.HAND_GRADS:
            return sac_grads.update(self, obs, act, reward, next_obs, done)
        return self.update_autograd(obs, act, reward, next_obs, done)

    def update_autograd(self, obs, act, reward, next_obs, done) -> dict[str, torch.Tensor]:
        """The update through autograd and grd_viz.model.losses (the reference of ``update``)."""
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            next_act, next_logp = self.actor.sample(next_obs)
            next_q = self.critic_target(next_obs, next_act)
        l_q, m_q = critic_loss(self.critic(obs, act), reward, done, next_q, next_logp, alpha, self.gamma)
        zero_grad(self.opt_critic)
        l_q.backward()
        adam_step(self.opt_critic)

        # J_pi on the updated critics (their weights take no gradient from it), and J_alpha: one
        # backward of the sum. The two share no parameter (J_pi uses alpha detached, J_alpha log pi
        # detached), so each gets exactly its own gradient, and one fused Adam call steps both.
        pi, logp = self.actor.sample(obs)
        self.critic.requires_grad_(False)
        l_pi, m_pi = actor_loss(self.critic(obs, pi), logp, alpha)
        l_a, m_a = alpha_loss(self.log_alpha, logp, self.target_entropy)
        zero_grad(self.opt_actor, self.opt_alpha)
        (l_pi + l_a).backward()
        self.critic.requires_grad_(True)
        adam_step(self.opt_actor, self.opt_alpha)

        with torch.no_grad():
            tgt, src = list(self.critic_target.parameters()), list(self.critic.parameters())
            torch._foreach_lerp_(tgt, src, self.tau)
        return {**m_q, **m_pi, **m_a, "sac/reward": reward.detach().mean()}

    @property
    def opt_actor(self) -> torch.optim.Optimizer:
        return self.adams["actor"].get()

    @property
    def opt_critic(self) -> torch.optim.Optimizer:
        return self.adams["critic"].get()

    @property
    def opt_alpha(self) -> torch.optim.Optimizer:
        return self.adams["alpha"].get()

    def optimizers(self):
        return {k: a.get() for k, a in self.adams.items()}
