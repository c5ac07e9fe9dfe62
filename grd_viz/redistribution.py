"""Reward redistribution: the one pluggable piece between the buffer and SAC.

A :class:`Redistributor` turns delayed returns into a per-step reward for SAC. The training loop
only ever calls the four methods below, so a baseline (IRCR, RRD, ...) is a new subclass
registered in :data:`METHODS`, and the loop does not change.

- ``update(traj, trans)``: one gradient step of whatever it learns; returns its metrics.
- ``reward(obs, act, next_obs)``: the redistributed reward r~ for a batch (no gradient).
- ``policy_mask()``: which state dims SAC sees (c^{s->pi}), or None for the whole state.
- ``masks()``: the learned causal masks (logits, P(edge), greedy), or None for a method without.
"""

from __future__ import annotations

import torch
from torch import nn

from .buffer import TrajectoryBatch, TransitionBatch
from .causal import CausalStructure, compact_state
from .config import TrainConfig
from .losses import dynamics_loss, reward_loss, sparsity_loss
from .networks import MDNDynamics, RewardModel


class Redistributor(nn.Module):
    """The interface. Subclasses hold their own networks and optimizer(s)."""

    name = "base"
    uses_trajectories = True  # does update() need M whole episodes?

    def update(self, traj: TrajectoryBatch | None, trans: TransitionBatch) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def reward(self, obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def policy_mask(self) -> torch.Tensor | None:
        return None

    def masks(self) -> dict[str, dict[str, torch.Tensor]] | None:
        return None

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {}


class GRD(Redistributor):
    """Generative Return Decomposition: phi_cau + phi_rew + phi_dyn, trained jointly (Alg. 1)."""

    name = "grd"

    def __init__(self, obs_dim: int, act_dim: int, cfg: TrainConfig):
        super().__init__()
        self.cfg = cfg
        self.lambdas = cfg.lambdas
        self.causal = CausalStructure(obs_dim, act_dim, init_gap=cfg.mask_init)
        self.reward_model = RewardModel(obs_dim, act_dim, cfg.hidden)
        self.dynamics = MDNDynamics(obs_dim, act_dim, cfg.hidden, cfg.n_gaussians)
        # One Adam over the three parts: L_rew reaches phi_rew and phi_cau's reward masks, L_dyn
        # phi_dyn and the dynamics masks, L_sp phi_cau only; one backward of the sum is Alg. 1.
        self.opt = torch.optim.Adam([
            {"params": [*self.reward_model.parameters(), *self.dynamics.parameters()]},
            {"params": list(self.causal.parameters()), "lr": cfg.causal_lr or cfg.lr},
        ], lr=cfg.lr, fused=True)

    def update(self, traj, trans):
        cfg = self.cfg
        # reward masks: one sample per trajectory step ('step') or one for the batch ('batch')
        per = {"s2r": traj.valid.shape, "a2r": traj.valid.shape} if cfg.reward_mask_sampling == "step" else {}
        masks = self.causal.sample(cfg.gumbel_tau, per)
        pred = self.reward_model(traj.obs, traj.act, masks["s2r"], masks["a2r"])
        l_rew, m_rew = reward_loss(pred, traj.valid, traj.returns, cfg.reward_loss_form)
        logit_pi, mean, log_std = self.dynamics(trans.obs, trans.act, masks["s2s"], masks["a2s"])
        l_dyn, m_dyn = dynamics_loss(logit_pi, mean, log_std, trans.next_obs)
        l_sp, m_sp = sparsity_loss(self.causal.logits(), self.lambdas, cfg.sparsity_form)
        self.opt.zero_grad(set_to_none=True)
        (l_rew + l_dyn + l_sp).backward()
        self.opt.step()
        return {**m_rew, **m_dyn, **m_sp}

    @torch.no_grad()
    def reward(self, obs, act, next_obs):
        g = self.causal.greedy()
        return self.reward_model(obs, act, g["s2r"], g["a2r"])

    @torch.no_grad()
    def policy_mask(self):
        if not self.cfg.compact_policy_state:
            return None
        g = self.causal.greedy()
        return compact_state(g["s2r"], g["s2s"], self.cfg.policy_horizon)

    @torch.no_grad()
    def masks(self):
        return {"logits": {k: v.detach().clone() for k, v in self.causal.logits().items()},
                "probs": self.causal.probs(), "greedy": self.causal.greedy()}

    def optimizers(self):
        return {"model": self.opt}


#: method name -> class; the CLI's --method choices.
METHODS: dict[str, type[Redistributor]] = {"grd": GRD}


def make_redistributor(method: str, obs_dim: int, act_dim: int, cfg: TrainConfig) -> Redistributor:
    return METHODS[method](obs_dim, act_dim, cfg)
