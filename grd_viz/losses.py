"""Every loss of GRD as a small pure function: tensors in, ``(loss, metrics)`` out.

Names follow the paper: L_rew (Eq. 4), L_dyn (Eq. 5), L_sp (Eq. 6), and SAC's J_Q, J_pi, J_alpha
(Eq. 8, with the environment's reward replaced by the redistributed one).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .networks import MDNDynamics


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


def sparsity_loss(logits: dict[str, torch.Tensor], lambdas, form: str = "ce"):
    """L_sp (Eq. 6): lambda_1..5 on s->r, a->r, off-diagonal s->s, diagonal s->s, a->s.

    Each edge is penalised by ``-log P(absent)`` (``form='ce'``, the authors' code: the
    cross-entropy of its softmax against 'absent') or by ``P(exists)`` (``'l1'``). Sums over edges.
    """
    def per_edge(l: torch.Tensor) -> torch.Tensor:
        if form == "l1":
            return torch.softmax(l, dim=-1)[..., 0]
        return -F.log_softmax(l, dim=-1)[..., 1]

    s2s = per_edge(logits["s2s"])
    diag = torch.diagonal(s2s)
    parts = {
        "s2r": per_edge(logits["s2r"]).sum(),
        "a2r": per_edge(logits["a2r"]).sum(),
        "s2s_offdiag": s2s.sum() - diag.sum(),
        "s2s_diag": diag.sum(),
        "a2s": per_edge(logits["a2s"]).sum(),
    }
    loss = sum(lam * p for lam, p in zip(lambdas, parts.values()))
    metrics = {f"loss/sp_{k}": v.detach() for k, v in parts.items()}
    metrics["loss/sp"] = loss.detach() if torch.is_tensor(loss) else torch.tensor(float(loss))
    return loss, metrics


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
