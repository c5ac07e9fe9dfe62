"""Every loss of GRD as a small pure function: tensors in, ``(loss, metrics)`` out.

Names follow the paper: L_rew (Eq. 4), L_dyn (Eq. 5), L_sp (Eq. 6), and SAC's J_Q, J_pi, J_alpha
(Eq. 8, with the environment's reward replaced by the redistributed one).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from grd_viz.model.networks import MDNDynamics


def reward_loss(pred: torch.Tensor, valid: torch.Tensor, returns: torch.Tensor, form: str = "mean"):
    """L_rew over M trajectories.

    pred (M, T) predicted Markovian rewards (padding positions are ignored through ``valid``),
    returns (M,) the observed episodic returns R. ``form='sum'``: mean_m (R_m - sum_t r_t)^2, the
    paper's Eq. 4; ``form='mean'``: mean_m (R_m / T_m - mean_t r_t)^2, the authors' code's
    per-step form (the same minimiser, a loss of per-step scale).
    """
    lengths = valid.sum(dim=1)
    total = (pred * valid).sum(dim=1)
    if form == "sum":
        err = returns - total
    else:
        err = (returns - total) / lengths
    loss = (err * err).mean()
    return loss, {"loss/rew": loss.detach()}


def randomized_return_loss(pred: torch.Tensor, picked: torch.Tensor, returns: torch.Tensor,
                           lengths: torch.Tensor, unbiased: bool = False):
    """RRD's loss on K sampled steps per episode (Ren et al. 2022, Eq. 6 and its unbiased form).

    pred (M, K) r^ on the sampled steps, picked (M, K) 1 for a real step (an episode shorter than K
    gives all its T steps), returns (M,) R, lengths (M,) T. Per episode (R/T - mean_k r^_k)^2;
    ``unbiased`` subtracts Var_k(r^) (1 - K/T) / K (sample variance, ddof 1), the variance of a
    K-of-T mean drawn without replacement, so the expectation is the full-episode loss.
    """
    k = picked.sum(dim=1)
    mean = (pred * picked).sum(dim=1) / k
    per = (returns / lengths - mean) ** 2
    metrics = {}
    if unbiased:
        var = (((pred - mean[:, None]) ** 2) * picked).sum(dim=1) / (k - 1).clamp(min=1)
        correction = var * (1 - k / lengths) / k
        per = per - correction
        metrics["loss/rrd_var"] = correction.detach().mean()
    loss = per.mean()
    metrics["loss/rew"] = loss.detach()
    return loss, metrics


def dynamics_loss(logit_pi: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor, next_obs: torch.Tensor):
    """L_dyn: the MDN's negative log-likelihood of s_{t+1}, averaged over samples and dims."""
    nll = -MDNDynamics.log_prob(logit_pi, mean, log_std, next_obs).mean()
    return nll, {"loss/dyn": nll.detach()}


SPARSITY_GROUPS = ("s2r", "a2r", "s2s_offdiag", "s2s_diag", "a2s")
"""L_sp's five groups, in the order of Table A2's lambda_1..5."""
REWARD_MASKS, DYNAMICS_MASKS = ("s2r", "a2r"), ("s2s", "a2s")


def edge_weights(logits: dict[str, torch.Tensor], lambdas, reduce: str = "sum",
                 gates: dict[str, torch.Tensor | float] | None = None,
                 reward_scale: torch.Tensor | float | None = None) -> dict[str, torch.Tensor]:
    """lambda per edge of each mask: the one place L_sp's groups are defined (the loss below and
    its hand-written gradient in grd_viz.fast.grd_grads both read it).

    ``reduce='mean'`` divides each group's lambda by its number of edges (the authors' code takes
    each group's mean); ``gates`` {"reward": g, "dynamics": g} (0 or 1) switch the reward masks'
    and the dynamics masks' terms off and on (the authors' gate on L_rew and L_dyn);
    ``reward_scale`` multiplies the reward masks' lambdas (relative weights: the variance of
    L_rew's target, so lambda_1 and lambda_2 are shares of it)."""
    l1, l2, l3, l4, l5 = (float(x) for x in lambdas)
    s2s = logits["s2s"]
    d = s2s.shape[0]
    kw = {"dtype": s2s.dtype, "device": s2s.device}
    eye = torch.eye(d, **kw)
    if reduce == "mean":
        n = {"s2r": logits["s2r"].shape[0], "a2r": logits["a2r"].shape[0], "off": max(d * (d - 1), 1), "diag": d,
             "a2s": logits["a2s"].shape[0] * d}
    else:
        n = dict.fromkeys(("s2r", "a2r", "off", "diag", "a2s"), 1)
    w = {"s2r": torch.full(logits["s2r"].shape[:-1], l1 / n["s2r"], **kw),
         "a2r": torch.full(logits["a2r"].shape[:-1], l2 / n["a2r"], **kw),
         "s2s": (l4 / n["diag"]) * eye + (l3 / n["off"]) * (1 - eye),
         "a2s": torch.full(logits["a2s"].shape[:-1], l5 / n["a2s"], **kw)}
    if gates is not None:
        for names, g in ((REWARD_MASKS, gates["reward"]), (DYNAMICS_MASKS, gates["dynamics"])):
            for k in names:
                w[k] = w[k] * g
    if reward_scale is not None:
        for k in REWARD_MASKS:
            w[k] = w[k] * reward_scale
    return w


def sparsity_gates(l_rew: torch.Tensor, l_dyn: torch.Tensor, reward_gate: float, dynamics_gate: float):
    """The authors' gate: the reward terms of L_sp count while L_rew <= ``reward_gate``, the
    dynamics terms while L_dyn <= ``dynamics_gate`` (each on the current batch's loss)."""
    return {"reward": (l_rew.detach() <= reward_gate).to(l_rew.dtype),
            "dynamics": (l_dyn.detach() <= dynamics_gate).to(l_dyn.dtype)}


def sparsity_loss(logits: dict[str, torch.Tensor], lambdas, form: str = "ce", reduce: str = "sum",
                  gates: dict[str, torch.Tensor | float] | None = None,
                  reward_scale: torch.Tensor | float | None = None):
    """L_sp (Eq. 6): lambda_1..5 on s->r, a->r, off-diagonal s->s, diagonal s->s, a->s.

    Each edge is penalised by ``-log P(absent)`` (``form='ce'``, the authors' code: the
    cross-entropy of its softmax against 'absent') or by ``P(exists)`` (``'l1'``); summed over a
    group's edges (``reduce='sum'``) or averaged (``'mean'``, the authors' code), gated by
    ``gates`` and the reward terms scaled by ``reward_scale`` (see :func:`edge_weights`). The
    metrics' per-group parts are the unweighted sums.
    """
    def per_edge(l: torch.Tensor) -> torch.Tensor:
        if form == "l1":
            return torch.softmax(l, dim=-1)[..., 0]
        return -F.log_softmax(l, dim=-1)[..., 1]

    w = edge_weights(logits, lambdas, reduce, gates, reward_scale)
    edges = {k: per_edge(logits[k]) for k in w}
    loss = sum((w[k] * e).sum() for k, e in edges.items())
    diag = torch.diagonal(edges["s2s"]).sum()
    parts = dict(zip(SPARSITY_GROUPS, (edges["s2r"].sum(), edges["a2r"].sum(), edges["s2s"].sum() - diag, diag,
                                       edges["a2s"].sum())))
    metrics = {f"loss/sp_{k}": v.detach() for k, v in parts.items()}
    metrics["loss/sp"] = loss.detach()
    if gates is not None:
        metrics["loss/sp_gate_rew"] = torch.as_tensor(gates["reward"]).detach()
        metrics["loss/sp_gate_dyn"] = torch.as_tensor(gates["dynamics"]).detach()
    if reward_scale is not None:
        metrics["loss/sp_scale_rew"] = torch.as_tensor(reward_scale).detach()
    return loss, metrics


def sparsity_terms(sp, l_rew: torch.Tensor, l_dyn: torch.Tensor, target_var: torch.Tensor, reward_gate: float,
                   dynamics_gate: float) -> dict:
    """``sparsity_loss``'s keyword arguments for one update under the plan ``sp``
    (``TrainConfig.sparsity_plan``): the gates if it is gated, the target's variance if relative."""
    return {"gates": sparsity_gates(l_rew, l_dyn, reward_gate, dynamics_gate) if sp.gate else None,
            "reward_scale": target_var if sp.relative else None}


def critic_loss(q: torch.Tensor, reward: torch.Tensor, done: torch.Tensor, next_q_target: torch.Tensor,
                next_logp: torch.Tensor, alpha: torch.Tensor, gamma: float):
    """J_Q: both critics (q is (2, B)) regress r + gamma (1 - done) (min Q' - alpha log pi')."""
    with torch.no_grad():
        soft_v = next_q_target.min(dim=0).values - alpha * next_logp
        target = reward + gamma * (1.0 - done) * soft_v
    loss = F.mse_loss(q, target.expand_as(q), reduction="none").mean(dim=1).sum()
    return loss, {"loss/critic": loss.detach(), "sac/q": q.detach().mean()}


def actor_loss(q_pi: torch.Tensor, logp: torch.Tensor, alpha: torch.Tensor):
    """J_pi: E[alpha log pi(a|s) - min_i Q_i(s, a)], a ~ pi."""
    loss = (alpha * logp - q_pi.min(dim=0).values).mean()
    return loss, {"loss/actor": loss.detach(), "sac/entropy": -logp.detach().mean()}


def alpha_loss(log_alpha: torch.Tensor, logp: torch.Tensor, target_entropy: float):
    """J_alpha: temperature towards the target entropy -d_a."""
    loss = -(log_alpha * (logp.detach() + target_entropy)).mean()
    return loss, {"loss/alpha": loss.detach(), "sac/alpha": log_alpha.detach().exp()}
