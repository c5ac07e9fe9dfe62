"""Reward redistribution: the one pluggable piece between the buffer and SAC.

A :class:`Redistributor` turns delayed returns into a per-step reward for SAC. The training loop
only ever calls the methods below, so a baseline is a subclass registered in :data:`CLASSES`,
and the loop does not change. Every subclass is built as ``cls(obs_dim, act_dim, cfg)``.

- ``step(traj, trans)``: one iteration of Algorithm 1's model part, ``(metrics, policy_mask,
  reward)``: the SAC batch's compact-state mask and per-step reward from the model as it is
  (lines 149-151), then ``update`` (lines 152-154). GRD runs the two in one compiled graph.
- ``update(traj, trans)``: one gradient step of whatever it learns; returns its metrics.
- ``train_reward(trans)``: the per-step reward SAC learns from, for a sampled batch.
- ``policy_and_reward(trans)``: ``(policy_mask(), train_reward(trans))``.
- ``reward(obs, act, next_obs)``: the redistributed reward r~ of a learned per-step model, for
  any states (eval, replay, drawing); None for a method that has no such model (IRCR, SAC).
- ``policy_mask()``: which state dims SAC sees (c^{s->pi}), or None for the whole state.
- ``masks()``: the learned causal masks (logits, P(edge), greedy), or None for a method without.

Methods (the paper's appendix C.1): ``grd``; ``rrd`` and ``rrd-unbiased`` (Ren et al. 2022);
``ircr`` (Gangwani et al. 2020); ``sac-delayed`` (SAC on the delayed reward as given: the floor)
and ``sac-dense`` (SAC on the dense reward: the oracle, the only reader of the dense reward).
"""

from __future__ import annotations

import torch
from torch import nn

from grd_viz.config import TrainConfig
from grd_viz.fast import compiling, grd_grads
from grd_viz.fast.optim import adam_step, zero_grad
from grd_viz.learn.adam import LazyAdam
from grd_viz.learn.buffer import TrajectoryBatch, TransitionBatch
from grd_viz.model.causal import CausalStructure, compact_state
from grd_viz.model.losses import (
    dynamics_loss,
    randomized_return_loss,
    reward_loss,
    sparsity_loss,
    sparsity_terms,
)
from grd_viz.model.networks import MDNDynamics, RewardModel, mlp


class Redistributor(nn.Module):
    """The interface. Subclasses hold their own networks and optimizer(s)."""

    name = "base"
    uses_trajectories = True    # does update() need M whole episodes?
    complete_transitions = False  # must SAC's transitions come from finished episodes?
    top_episodes = 0  # > 0: half of SAC's batch from the buffer's top episodes (IRCR)
    has_reward_model = True     # does reward() give a per-step r~ for any (s, a, s')?

    def __init__(self, obs_dim: int, act_dim: int, cfg: TrainConfig):
        super().__init__()
        self.cfg = cfg

    def step(self, traj: TrajectoryBatch | None, trans: TransitionBatch):
        """``(update's metrics, policy_mask, reward)``, the mask and reward computed before the update
        as Algorithm 1 orders it: SAC learns this iteration from the model it sampled with."""
        mask, reward = self.policy_and_reward(trans)
        return self.update(traj, trans), mask, reward

    def update(self, traj: TrajectoryBatch | None, trans: TransitionBatch) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def train_reward(self, trans: TransitionBatch) -> torch.Tensor:
        return self.reward(trans.obs, trans.act, trans.next_obs)

    def reward(self, obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor | None:
        raise NotImplementedError

    def score(self, obs: torch.Tensor, act: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """``reward`` with gradients (methods with a reward model only)."""
        raise NotImplementedError(f"{self.name} has no per-step reward model")

    def policy_mask(self) -> torch.Tensor | None:
        return None

    def policy_and_reward(self, trans: TransitionBatch) -> tuple[torch.Tensor | None, torch.Tensor]:
        return self.policy_mask(), self.train_reward(trans)

    def masks(self) -> dict[str, dict[str, torch.Tensor]] | None:
        return None

    adams: dict = {}  # name -> LazyAdam: each optimizer, made at its first use

    @property
    def opt(self) -> torch.optim.Optimizer:
        return self.adams["model"].get()

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {k: a.get() for k, a in self.adams.items()}


class GRD(Redistributor):
    """Generative Return Decomposition: phi_cau + phi_rew + phi_dyn, trained jointly (Alg. 1)."""

    name = "grd"

    def __init__(self, obs_dim: int, act_dim: int, cfg: TrainConfig):
        super().__init__(obs_dim, act_dim, cfg)
        self.sp = cfg.sparsity_plan  # L_sp's weights and form, resolved for the task
        self.lambdas = self.sp.lambdas
        self.causal = CausalStructure(obs_dim, act_dim, init_gap=cfg.mask_init)
        self.reward_model = RewardModel(obs_dim, act_dim, cfg.hidden)
        self.dynamics = MDNDynamics(obs_dim, act_dim, cfg.hidden, cfg.n_gaussians)
        # --reward-edges evidence: the s->r, a->r edges the evidence confirms, once it has been taken
        # (not in the state dict: a checkpoint stores them with its evidence)
        self.register_buffer("decided_s2r", torch.ones(obs_dim, device="cpu"), persistent=False)
        self.register_buffer("decided_a2r", torch.ones(act_dim, device="cpu"), persistent=False)
        self.use_decided = False
        # One Adam over the three parts: L_rew reaches phi_rew and phi_cau's reward masks, L_dyn
        # phi_dyn and the dynamics masks, L_sp phi_cau only; one backward of the sum is Alg. 1.
        self.adams = {"model": LazyAdam([
            {"params": [*self.reward_model.parameters(), *self.dynamics.parameters()]},
            {"params": list(self.causal.parameters()), "lr": cfg.causal_lr or cfg.lr},
        ], cfg.lr)}
        self.compiled = cfg.compile  # update through torch.compile (turned off if that fails)

    def update(self, traj, trans):
        """One step of the generative model. Compiled (``self.compiled``): the hand-written
        gradients of grd_grads through torch.compile, in the trainer's program (``step``'s, whose
        c^{s->pi} and r~ of the SAC batch it drops: one program for both); else (or with
        ``compiling.HAND_GRADS = False``) the autograd form, which is the faster of the two
        eagerly (its fused oneDNN layers)."""
        if compiling.HAND_GRADS and self.compiled:
            return grd_grads.step(self, traj, trans)[0]
        return self.update_autograd(traj, trans)

    def update_autograd(self, traj, trans):
        """The step through autograd and grd_viz.model.losses (the reference of ``update``)."""
        cfg = self.cfg
        # reward masks: one sample per trajectory step ('step') or one for the batch ('batch')
        per = {"s2r": traj.valid.shape, "a2r": traj.valid.shape} if cfg.reward_mask_sampling == "step" else {}
        masks = self.causal.sample(cfg.gumbel_tau, per)
        pred = self.reward_model(traj.obs, traj.act, masks["s2r"], masks["a2r"])
        l_rew, m_rew = reward_loss(pred, traj.valid, traj.returns, cfg.reward_loss_form)
        logit_pi, mean, log_std = self.dynamics(trans.obs, trans.act, masks["s2s"], masks["a2s"])
        l_dyn, m_dyn = dynamics_loss(logit_pi, mean, log_std, trans.next_obs)
        terms = sparsity_terms(self.sp, l_rew, l_dyn, traj.target_var, cfg.reward_gate, cfg.dynamics_gate)
        l_sp, m_sp = sparsity_loss(self.causal.logits(), self.lambdas, self.sp.form, self.sp.reduce, **terms)
        zero_grad(self.opt)
        (l_rew + l_dyn + l_sp).backward()
        adam_step(self.opt)
        return {**m_rew, **m_dyn, **m_sp}

    def reward_edges(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The s->r and a->r masks r~ and c^{s->pi} use: the greedy ones, or with ``--reward-edges
        evidence`` the evidence's once it has been taken."""
        if self.use_decided:
            return self.decided_s2r, self.decided_a2r
        g = self.causal.greedy()
        return g["s2r"], g["a2r"]

    def decide_reward_edges(self, s2r, a2r) -> None:
        """Use these s->r, a->r edges from now on (``--reward-edges evidence``)."""
        self.decided_s2r.copy_(torch.as_tensor(s2r, dtype=torch.float32))
        self.decided_a2r.copy_(torch.as_tensor(a2r, dtype=torch.float32))
        self.use_decided = True

    def score(self, obs, act, next_obs):
        """r~ under the reward edges in use, differentiable in its inputs (for attributions)."""
        s2r, a2r = self.reward_edges()
        return self.reward_model(obs, act, s2r, a2r)

    @torch.no_grad()
    def reward(self, obs, act, next_obs):
        """r~ under the reward edges in use (``score``'s, to float32 rounding), through the
        updates' products (``grd_grads.reward``)."""
        return grd_grads.reward(self, obs, act)

    @torch.no_grad()
    def policy_mask(self):
        if not self.cfg.compact_policy_state:
            return None
        return compact_state(self.reward_edges()[0], self.causal.greedy()["s2s"], self.cfg.policy_horizon)

    def step(self, traj, trans):
        """Compiled: the mask, the reward and the model step in one graph (``grd_grads.step``)."""
        if compiling.HAND_GRADS and self.compiled:
            return grd_grads.step(self, traj, trans)
        return super().step(traj, trans)

    @torch.no_grad()
    def masks(self):
        return {"logits": {k: v.detach().clone() for k, v in self.causal.logits().items()},
                "probs": self.causal.probs(), "greedy": self.causal.greedy()}



class RRD(Redistributor):
    """Randomized Return Decomposition (Ren et al., ICLR 2022): a reward MLP on (s, a, s' - s).

    Per update, K steps (``cfg.rrd_samples``, 64) drawn without replacement from each of M episodes;
    mean r^ over them regressed onto R / T. ``unbiased`` subtracts the sampling variance of that
    mean, Var(r^) (1 - K/T) / K, so the loss estimates the full-episode one without bias.
    """

    name = "rrd"
    unbiased = False

    def __init__(self, obs_dim: int, act_dim: int, cfg: TrainConfig):
        super().__init__(obs_dim, act_dim, cfg)
        self.net = mlp(obs_dim + act_dim + obs_dim, cfg.hidden, 1)
        self.adams = {"model": LazyAdam([{"params": list(self.net.parameters())}], cfg.lr)}

    def _r(self, obs, act, next_obs):
        return self.net(torch.cat([obs, act, next_obs - obs], dim=-1)).squeeze(-1)

    def score(self, obs, act, next_obs):
        return self._r(obs, act, next_obs)

    def update(self, traj, trans):
        k = min(self.cfg.rrd_samples, traj.valid.shape[1])
        # K distinct valid steps per episode: the top-K of uniform keys, invalid steps keyed last
        keys = torch.rand(traj.valid.shape, device=traj.valid.device).masked_fill(traj.valid == 0, -1.0)
        idx = keys.topk(k, dim=1).indices                                        # (M, K)
        take = lambda x: x.gather(1, idx[..., None].expand(-1, -1, x.shape[-1]))  # noqa: E731
        picked = traj.valid.gather(1, idx)                                       # 0 where T < K
        pred = self._r(take(traj.obs), take(traj.act), take(traj.next_obs))
        loss, metrics = randomized_return_loss(pred, picked, traj.returns, traj.valid.sum(1), self.unbiased)
        zero_grad(self.opt)
        loss.backward()
        adam_step(self.opt)
        return metrics

    @torch.no_grad()
    def reward(self, obs, act, next_obs):
        return self._r(obs, act, next_obs)



class RRDUnbiased(RRD):
    name = "rrd-unbiased"
    unbiased = True


class IRCR(Redistributor):
    """Iterative Relative Credit Refinement (Gangwani et al. 2020) as RRD's code implements it (the
    paper's comparison used that code): every transition's reward is its episode's return,
    min-max normalised over the buffer's finished episodes and the top ones; half of each SAC
    batch comes from the 10 highest-return episodes seen so far, kept after the buffer drops them
    (``ReplayBuffer.sample_ircr``). No learned model. RRD's code also ran it with a 300k buffer,
    tau 0.001 and batch 512 (``--buffer-size 300000 --tau 0.001 --batch-size 512``)."""

    name = "ircr"
    uses_trajectories = False
    complete_transitions = True
    has_reward_model = False
    top_episodes = 10

    def update(self, traj, trans):
        return {}

    def train_reward(self, trans):
        lo, hi = trans.return_range
        return (trans.episode_return - lo) / (hi - lo) if hi > lo else torch.zeros_like(trans.episode_return)

    def reward(self, obs, act, next_obs):
        return None


class SACDelayed(Redistributor):
    """The floor: SAC on the delayed reward as the env gives it (R at the last step, 0 before)."""

    name = "sac-delayed"
    uses_trajectories = False
    has_reward_model = False

    def update(self, traj, trans):
        return {}

    def train_reward(self, trans):
        return trans.delayed

    def reward(self, obs, act, next_obs):
        return None


class SACDense(SACDelayed):
    """The oracle: SAC on the dense per-step reward, which no other method ever sees."""

    name = "sac-dense"

    def train_reward(self, trans):
        return trans.dense


#: method name (the CLI's --method choices) -> its Redistributor class
CLASSES: dict[str, type[Redistributor]] = {
    "grd": GRD, "rrd": RRD, "rrd-unbiased": RRDUnbiased, "ircr": IRCR, "sac-delayed": SACDelayed, "sac-dense": SACDense,
}


def has_reward_model(method: str) -> bool:
    """Whether ``method`` learns a per-step reward model (so it can score any episode)."""
    return method in CLASSES and CLASSES[method].has_reward_model


def make_redistributor(method: str, obs_dim: int, act_dim: int, cfg: TrainConfig) -> Redistributor:
    return CLASSES[method](obs_dim, act_dim, cfg)
