"""The networks of Table A1: phi_rew, phi_dyn (an MDN), the SAC actor and twin critics."""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0     # actor (CleanRL's bounds)
LOG_STD_SPAN = 0.5 * (LOG_STD_MAX - LOG_STD_MIN)
HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
MDN_LOG_STD_MIN, MDN_LOG_STD_MAX = -7.0, 4.0


def onednn_available() -> bool:
    """Whether this torch build has oneDNN with its linear op (``torch.ops.mkldnn._linear_pointwise``)."""
    try:
        return torch.backends.mkldnn.is_available() and hasattr(torch.ops.mkldnn, "_linear_pointwise")
    except (AttributeError, RuntimeError):
        return False


FUSED = onednn_available()
"""Whether the fast paths run: Linear + ReLU as one oneDNN call (:func:`linear_relu`), a
one-output layer as a matrix-vector product. The same functions; False gives the plain PyTorch
layers (the FLOP counter and the side-by-side timing of ``bench/throughput.py`` use it)."""


class _LinearReLU(torch.autograd.Function):
    """relu(x W^T + b) in one oneDNN call (bias and ReLU fused into the GEMM: the activation is
    written once instead of three times); the backward is the usual one, with the weight gradient
    taken in the faster layout for narrow inputs."""

    @staticmethod
    def forward(ctx, x, weight, bias):
        y = torch.ops.mkldnn._linear_pointwise(x, weight, bias, "relu", [], "")
        ctx.save_for_backward(x, weight, y)
        return y

    @staticmethod
    def backward(ctx, grad):
        x, weight, y = ctx.saved_tensors
        g = torch.ops.aten.threshold_backward(grad, y, 0.0)
        gx = g @ weight if ctx.needs_input_grad[0] else None
        gw = None
        if ctx.needs_input_grad[1]:
            gw = (x.t() @ g).t() if x.shape[1] < 64 else g.t() @ x
        gb = g.sum(0) if ctx.needs_input_grad[2] else None
        return gx, gw, gb


FUSED_MIN_ROWS = 1024
"""Below this many rows (SAC's batch of 256, one acting step) oneDNN's per-call setup costs more
than the fusion saves, and the plain layers run (measured with ``bench/throughput.py``)."""


def _fuse(x: torch.Tensor) -> bool:
    # not inside torch.compile: inductor cannot lower oneDNN's fused op, and fuses the plain form itself
    return (FUSED and x.device.type == "cpu" and x.numel() >= FUSED_MIN_ROWS * x.shape[-1]
            and not torch.compiler.is_compiling())


def linear_relu(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``relu(F.linear(x, weight, bias))`` for x of shape (..., in)."""
    if not _fuse(x):  # in place: the linear's backward does not need its output
        return torch.relu_(F.linear(x, weight, bias))
    lead = x.shape[:-1]
    y = _LinearReLU.apply(x.reshape(-1, x.shape[-1]).contiguous(), weight.contiguous(), bias)
    return y.view(*lead, y.shape[-1])


class MLP(nn.Sequential):
    """FC(hidden) - ReLU - FC(hidden) - ReLU - FC(out), an ``nn.Sequential`` (its parameter names
    are those of the plain form), each FC-ReLU pair through :func:`linear_relu`."""

    def __init__(self, inp: int, hidden: int, out: int):
        super().__init__(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, out))

    # The layers by name (the state-dict keys stay the Sequential's indices 0, 2, 4).
    @property
    def fc1(self) -> nn.Linear:
        return self[0]

    @property
    def fc2(self) -> nn.Linear:
        return self[2]

    @property
    def out(self) -> nn.Linear:
        return self[4]

    def forward(self, x):
        return self.head(linear_relu(x, self.fc1.weight, self.fc1.bias))

    def head(self, h):
        """The layers after the first FC-ReLU."""
        h = linear_relu(h, self.fc2.weight, self.fc2.bias)
        last = self.out
        if not FUSED:
            return last(h)
        lead = h.shape[:-1]
        h = h.reshape(-1, h.shape[-1])
        if last.out_features == 1:  # a matrix-vector product: its backward is an outer product,
            y = torch.mv(h, last.weight[0]) + last.bias  # not a GEMM with an inner dimension of 1
        else:  # the MDN's 3K outputs: autograd's input gradient g W is row-major, so the ReLU
            y = last(h)  # backward below reads it in order (a transposed one is a strided pass)
        return y.view(*lead, last.out_features)


def mlp(inp: int, hidden: int, out: int) -> MLP:
    """FC(hidden) - ReLU - FC(hidden) - ReLU - FC(out)."""
    return MLP(inp, hidden, out)


class RewardModel(nn.Module):
    """phi_rew (Eq. A15/A16): r = FCs([c^{s->r} * s, c^{a->r} * a])."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.net = mlp(obs_dim + act_dim, hidden, 1)

    def forward(self, obs, act, s_mask, a_mask):
        return self.net(torch.cat([obs * s_mask, act * a_mask], dim=-1)).squeeze(-1)


class MDNDynamics(nn.Module):
    """phi_dyn (Eq. A17): one MDN shared by all next-state dims.

    For target dim j its input is ``[C^{s->s}[:, j] * s, C^{a->s}[:, j] * a, onehot(j)]``. The
    one-hot is ours: without it a shared net cannot tell apart two targets with the
    same parents. Outputs per target: mixture logits, means and log standard deviations of
    ``n_gaussians`` components; the scale is exp(log std) (the authors' code skips the exp: a bug).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: int, n_gaussians: int = 3):
        super().__init__()
        self.obs_dim, self.k = obs_dim, n_gaussians
        self.net = mlp(obs_dim + act_dim + obs_dim, hidden, 3 * n_gaussians)
        # made on the CPU even under torch.device("meta") (a checkpoint's shape check): torch.eye on
        # the meta device runs its Python reference, which imports torch's compiler stack
        self.register_buffer("eye", torch.eye(obs_dim, device="cpu"), persistent=False)

    def forward(self, obs, act, s2s, a2s):
        """obs (N, d_s), act (N, d_a), s2s (d_s, d_s), a2s (d_a, d_s) -> 3 x (N, d_s, K).

        The first layer is evaluated without building the (N, d_s, 2 d_s + d_a) masked inputs:
        the masks are shared by the batch, so they fold into one weight per target,
        ``W_j = [diag(C^{s->s}[:, j]) W_s ; diag(C^{a->s}[:, j]) W_a]``, and the one-hot's
        columns become a per-target bias. One (N, d_s + d_a) x (d_s + d_a, d_s H) product gives
        every target's first hidden layer: the same function as the concatenated form
        (``forward_concat``), with a fraction of its memory traffic.
        """
        first = self.net.fc1
        d_s, d_a = self.obs_dim, act.shape[-1]
        w_s, w_a, w_e = first.weight.split([d_s, d_a, d_s], dim=1)       # (H, d_s), (H, d_a), (H, d_s)
        w = torch.cat([s2s[:, :, None] * w_s.T[:, None, :],            # (source, target, H)
                       a2s[:, :, None] * w_a.T[:, None, :]], dim=0)    # (d_s + d_a, target, H)
        bias = (w_e.T + first.bias).reshape(-1)                        # onehot(j) W_e + b, per target
        # a plain GEMM here: oneDNN's fused kernel is slow with an inner dimension of d_s + d_a
        h = torch.relu_(torch.addmm(bias, torch.cat([obs, act], dim=-1), w.reshape(d_s + d_a, -1)))  # (N, target*H)
        out = self.net.head(h.view(obs.shape[0], d_s, -1))
        logit_pi, mean, log_std = out.split(self.k, dim=-1)
        return logit_pi, mean, log_std.clamp(MDN_LOG_STD_MIN, MDN_LOG_STD_MAX)

    def forward_concat(self, obs, act, s2s, a2s):
        """The literal form of Eq. A17 with the one-hot: a reference for ``forward``."""
        n = obs.shape[0]
        xs = obs[:, None, :] * s2s.T[None]          # (N, target, source)
        xa = act[:, None, :] * a2s.T[None]          # (N, target, action)
        onehot = self.eye[None].expand(n, -1, -1)   # (N, target, d_s)
        out = self.net(torch.cat([xs, xa, onehot], dim=-1))
        logit_pi, mean, log_std = out.split(self.k, dim=-1)
        return logit_pi, mean, log_std.clamp(MDN_LOG_STD_MIN, MDN_LOG_STD_MAX)

    @staticmethod
    def log_prob(logit_pi, mean, log_std, target):
        """log p(target) under the mixture, per (sample, dim): (N, d_s)."""
        z = (target[..., None] - mean) * torch.exp(-log_std)
        comp = -0.5 * z * z - log_std - HALF_LOG_2PI
        return torch.logsumexp(F.log_softmax(logit_pi, dim=-1) + comp, dim=-1)


class Actor(nn.Module):
    """Squashed-Gaussian SAC actor: FC256-FC256-FC(2 d_a), tanh, scaled to the action bounds."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int, low, high):
        super().__init__()
        self.net = mlp(obs_dim, hidden, 2 * act_dim)
        low, high = np.asarray(low, np.float32), np.asarray(high, np.float32)  # no tensor arithmetic: see MDNDynamics
        self.register_buffer("scale", torch.tensor((high - low) / 2))
        self.register_buffer("bias", torch.tensor((high + low) / 2))

    def forward(self, obs):
        mean, raw = self.net(obs).chunk(2, dim=-1)
        return mean, LOG_STD_MIN + LOG_STD_SPAN * (torch.tanh(raw) + 1)

    def squash(self, out: torch.Tensor, eps: torch.Tensor, with_logp: bool = True):
        """The head on the net's output (B, 2 d_a) and the noise eps: (action, log pi(action),
        the intermediates its backward needs; ``grd_viz.fast.sac_grads``). ``with_logp=False``: the
        same action, then None, None."""
        mean, raw = out.chunk(2, dim=-1)
        t = torch.tanh(raw)
        log_std = LOG_STD_MIN + LOG_STD_SPAN * (t + 1)
        std = log_std.exp()
        y = torch.tanh(mean + std * eps)
        action = y * self.scale + self.bias
        if not with_logp:
            return action, None, None
        den = self.scale * (1 - y * y) + 1e-6
        # log N(u; mean, std) with (u - mean) / std written as the noise it is (same value and gradients)
        logp = (-0.5 * eps * eps - log_std - HALF_LOG_2PI).sum(-1) - torch.log(den).sum(-1)
        return action, logp, (t, std, eps, y, den)

    def sample(self, obs, with_logp: bool = True):
        """(action, log pi(action)) with the reparameterisation trick; ``with_logp=False``: the
        same action (the same noise drawn) and None, for acting."""
        out = self.net(obs)
        eps = torch.randn(*out.shape[:-1], out.shape[-1] // 2, device=out.device)
        action, logp, _ = self.squash(out, eps, with_logp)
        return action, logp

    def deterministic(self, obs):
        mean, _ = self(obs)
        return torch.tanh(mean) * self.scale + self.bias


class EnsembleLinear(nn.Module):
    """E independent linear layers applied in one batched matmul: (E, B, in) -> (E, B, out)."""

    def __init__(self, ensemble: int, inp: int, out: int):
        super().__init__()
        bound = 1 / math.sqrt(inp)  # nn.Linear's default init
        self.weight = nn.Parameter(torch.empty(ensemble, inp, out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(ensemble, 1, out).uniform_(-bound, bound))

    def forward(self, x):
        # bmm, then the bias in place: baddbmm broadcasting a (E, 1, out) bias is much slower for
        # the critics' one-output layer; bmm's backward needs its inputs, not its output
        return torch.bmm(x, self.weight).add_(self.bias)


class TwinCritic(nn.Module):
    """Two Q networks FC256-FC256-FC1, evaluated together (one batched matmul per layer)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        self.l1 = EnsembleLinear(2, obs_dim + act_dim, hidden)
        self.l2 = EnsembleLinear(2, hidden, hidden)
        self.l3 = EnsembleLinear(2, hidden, 1)

    def forward(self, obs, act):
        """-> (2, B): Q1 and Q2."""
        x = torch.cat([obs, act], dim=-1).expand(2, -1, -1)
        x = torch.relu_(self.l1(x))  # in place (baddbmm's backward needs its inputs, not its output):
        x = torch.relu_(self.l2(x))  # one activation buffer a layer instead of two
        return self.l3(x).squeeze(-1)
