"""phi_cau: the causal structure as free logits, and what is derived from it.

Four logit tensors, one 2-vector ``[exists, absent]`` per possible edge (appendix C.2):

==========  ==============  ======================================
name        shape           edge
==========  ==============  ======================================
``s2r``     (d_s, 2)        s_i,t -> r_t            (c^{s->r})
``a2r``     (d_a, 2)        a_k,t -> r_t            (c^{a->r})
``s2s``     (d_s, d_s, 2)   s_i,t -> s_j,t+1        (C^{s->s}[i, j], [source, target])
``a2s``     (d_a, d_s, 2)   a_k,t -> s_j,t+1        (C^{a->s}[k, j])
==========  ==============  ======================================

- ``probs()``:  P(edge) = softmax(logits)[..., 0]  (Eq. A12)
- ``sample()``: hard straight-through Gumbel-Softmax masks for training (Eq. A13)
- ``greedy()``: logit_exists >= logit_absent, for inference, policy learning and drawing (Eq. A14)
- ``compact_state()``: c^{s->pi} (Eq. 7), per dimension, to any horizon K.
"""

from __future__ import annotations

import torch
from torch import nn

MASK_NAMES = ("s2r", "a2r", "s2s", "a2s")


def mask_shapes(obs_dim: int, act_dim: int) -> dict[str, tuple[int, ...]]:
    return {"s2r": (obs_dim,), "a2r": (act_dim,), "s2s": (obs_dim, obs_dim), "a2s": (act_dim, obs_dim)}


def st_forward(logits: torch.Tensor, noise: torch.Tensor, tau: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The hard sample ``[l0 - l1 + noise > 0]`` of logits (*edges, 2) and noise (*batch, *edges),
    and z = (l0 - l1 + noise) / tau, which its backward needs."""
    z = (noise + (logits[..., 0] - logits[..., 1])).div_(tau)
    return (z > 0).to(logits.dtype), z


def st_backward(grad: torch.Tensor, z: torch.Tensor, tau: float, batch_dims: int) -> torch.Tensor:
    """The logits' gradient (*edges, 2) from the hard sample's ``grad``: that of the soft sample
    sigmoid(z), summed over the ``batch_dims`` leading dims of independent samples."""
    g = torch.ops.aten.sigmoid_backward(grad, torch.sigmoid(z))  # grad * s (1 - s)
    if batch_dims:
        g = g.sum(dim=tuple(range(batch_dims)))
    g = g / tau
    return torch.stack([g, -g], dim=-1)


class _StraightThroughLogistic(torch.autograd.Function):
    """:func:`st_forward` forward, :func:`st_backward` backward.

    The composite ``hard + (soft - soft.detach())`` takes about ten elementwise passes over the
    (M, T, d) per-step samples forward and as many backward; this is two forward and three
    backward, with the same
    values and gradients. Leading ``batch`` dims of ``noise`` beyond ``logits``' are independent
    samples of the same edges: their gradients are summed onto the logits here.
    ``grd_viz.fast.grd_grads`` calls the same two functions without autograd.
    """

    @staticmethod
    def forward(ctx, logits, noise, tau: float):
        hard, z = st_forward(logits, noise, tau)
        ctx.save_for_backward(z)
        ctx.tau, ctx.batch = tau, noise.dim() - (logits.dim() - 1)
        return hard

    @staticmethod
    def backward(ctx, grad):
        (z,) = ctx.saved_tensors
        return st_backward(grad, z, ctx.tau, ctx.batch), None, None


def logistic_from_uniform(u: torch.Tensor) -> torch.Tensor:
    """Logistic(0, 1) draws from Uniform(0, 1) ones (clamped away from 0 and 1)."""
    return torch.logit(u.clamp(1e-6, 1 - 1e-6))


def logistic_noise(shape: tuple[int, ...], dtype=torch.float32, device=None) -> torch.Tensor:
    """Logistic(0, 1) draws: the difference of two independent Gumbel(0, 1) draws."""
    return logistic_from_uniform(torch.rand(shape, dtype=dtype, device=device))


def straight_through_gumbel(logits: torch.Tensor, tau: float, noise: torch.Tensor | None = None,
                            batch: tuple[int, ...] = ()) -> torch.Tensor:
    """A hard {0, 1} sample of 'exists' whose gradient is that of the soft Gumbel-Softmax sample.

    For two classes, Gumbel-Softmax over ``[exists, absent]`` is exactly the binary Concrete
    distribution: ``softmax((l + g) / tau)[0] = sigmoid((l0 - l1 + g0 - g1) / tau)`` and
    ``g0 - g1`` is Logistic(0, 1). One logistic draw per edge replaces two Gumbel draws and a
    softmax (the same distribution, a third of the cost). The hard sample is ``soft > 1/2``, i.e.
    ``l0 - l1 + noise > 0``. ``batch``: leading dims of independent samples, shape
    ``(*batch, *logits.shape[:-1])``; ``noise`` fixes the draw (tests).
    """
    if noise is None:
        noise = logistic_noise((*batch, *logits.shape[:-1]), logits.dtype, logits.device)
    return _StraightThroughLogistic.apply(logits, noise, tau)


def greedy_mask(logits: torch.Tensor) -> torch.Tensor:
    return (logits[..., 0] >= logits[..., 1]).to(logits.dtype)


def kept(greedy):
    """Which edges a greedy mask keeps, as a boolean numpy array: its 0/1 values (a tensor or an
    array, a mask as stored or as drawn) read as kept where 1. Every view asks this, and only this."""
    import numpy as np

    if torch.is_tensor(greedy):
        greedy = greedy.detach().float().cpu().numpy()
    return np.asarray(greedy, dtype=np.float64) > 0.5


def greedy_of_probs(probs):
    """The greedy mask from P(edge) alone (logit_exists >= logit_absent is P >= 1/2), for masks
    stored without their greedy values."""
    import numpy as np

    if torch.is_tensor(probs):
        return (probs >= 0.5).float()
    return (np.asarray(probs) >= 0.5).astype(np.float32)


def edge_probs(logits: torch.Tensor) -> torch.Tensor:
    return torch.softmax(logits, dim=-1)[..., 0]


def compact_state(s2r: torch.Tensor, s2s: torch.Tensor, horizon: int = 1) -> torch.Tensor:
    """c^{s->pi} (Eq. 7): state dims that are reward parents, or reach one within ``horizon`` steps.

    ``s2r`` is (d_s,) and ``s2s`` is (d_s, d_s) indexed [source, target], both binary. With K = 1:
    c_i = c^{s->r}_i OR any_j (C^{s->s}[i, j] AND c^{s->r}_j). Each further step adds the parents
    (through C^{s->s}) of the set so far. Returns a {0, 1} tensor of s2r's dtype.
    """
    reach = s2r > 0.5  # (tensors: kept() is the same test for arrays)
    edges = s2s > 0.5
    for _ in range(horizon):
        reach = reach | (edges & reach[None, :]).any(dim=1)
    return reach.to(s2r.dtype)


class CausalStructure(nn.Module):
    """The four mask-logit tensors of phi_cau."""

    def __init__(self, obs_dim: int, act_dim: int, init_gap: float = 0.0):
        super().__init__()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        for name, shape in mask_shapes(obs_dim, act_dim).items():
            init = torch.zeros(*shape, 2)
            init[..., 0] = init_gap / 2
            init[..., 1] = -init_gap / 2
            self.register_parameter(name, nn.Parameter(init))

    def logits(self) -> dict[str, torch.Tensor]:
        return {n: getattr(self, n) for n in MASK_NAMES}

    def sample(self, tau: float, batch: dict[str, tuple[int, ...]] | None = None) -> dict[str, torch.Tensor]:
        """Hard ST Gumbel masks; ``batch[name]`` adds leading dims of independent samples."""
        batch = batch or {}
        out = {}
        for n, l in self.logits().items():
            out[n] = straight_through_gumbel(l, tau, batch=tuple(batch.get(n, ())))
        return out

    @torch.no_grad()
    def greedy(self) -> dict[str, torch.Tensor]:
        return {n: greedy_mask(l) for n, l in self.logits().items()}

    @torch.no_grad()
    def probs(self) -> dict[str, torch.Tensor]:
        return {n: edge_probs(l) for n, l in self.logits().items()}


def f1_score(learned, true) -> float:
    """F1 of a learned binary mask against the true one (1.0 when both are empty)."""
    import numpy as np

    l, t = np.asarray(learned).astype(bool).ravel(), np.asarray(true).astype(bool).ravel()
    tp = int((l & t).sum())
    fp, fn = int((l & ~t).sum()), int((~l & t).sum())
    return 1.0 if tp + fp + fn == 0 else 2 * tp / (2 * tp + fp + fn)


def structure_scores(learned: dict, true: dict) -> dict[str, dict[str, float]]:
    """Per mask known in both: precision, recall, F1 and structural Hamming distance (edges added
    + removed) against the truth (precision or recall 1.0 where nothing was kept or is true)."""
    import numpy as np

    out = {}
    for name in MASK_NAMES:
        if name in learned and name in true:
            l = np.asarray(learned[name]).astype(bool)
            t = np.asarray(true[name]).astype(bool)
            tp = int((l & t).sum())
            out[name] = {"precision": float(tp / l.sum()) if l.sum() else 1.0,
                         "recall": float(tp / t.sum()) if t.sum() else 1.0,
                         "f1": f1_score(l, t), "shd": int((l != t).sum())}
    return out
