"""The networks of Table A1: phi_rew, phi_dyn (an MDN), the SAC actor and twin critics."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0     # actor (CleanRL's bounds)
MDN_LOG_STD_MIN, MDN_LOG_STD_MAX = -7.0, 4.0


def mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    """FC(hidden) - ReLU - FC(hidden) - ReLU - FC(out)."""
    return nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, out))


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
    one-hot is ours (GRD-NOTES.md): without it a shared net cannot tell apart two targets with the
    same parents. Outputs per target: mixture logits, means and log standard deviations of
    ``n_gaussians`` components; the scale is exp(log std) (the authors' code skips the exp: a bug).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: int, n_gaussians: int = 3):
        super().__init__()
        self.obs_dim, self.k = obs_dim, n_gaussians
        self.net = mlp(obs_dim + act_dim + obs_dim, hidden, 3 * n_gaussians)
        self.register_buffer("eye", torch.eye(obs_dim), persistent=False)

    def forward(self, obs, act, s2s, a2s):
        """obs (N, d_s), act (N, d_a), s2s (d_s, d_s), a2s (d_a, d_s) -> 3 x (N, d_s, K)."""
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
        comp = -0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)
        return torch.logsumexp(F.log_softmax(logit_pi, dim=-1) + comp, dim=-1)


class Actor(nn.Module):
    """Squashed-Gaussian SAC actor: FC256-FC256-FC(2 d_a), tanh, scaled to the action bounds."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int, low, high):
        super().__init__()
        self.net = mlp(obs_dim, hidden, 2 * act_dim)
        low, high = torch.as_tensor(low, dtype=torch.float32), torch.as_tensor(high, dtype=torch.float32)
        self.register_buffer("scale", (high - low) / 2)
        self.register_buffer("bias", (high + low) / 2)

    def forward(self, obs):
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1)
        return mean, log_std

    def sample(self, obs):
        """(action, log pi(action)) with the reparameterisation trick."""
        mean, log_std = self(obs)
        std = log_std.exp()
        u = mean + std * torch.randn_like(mean)
        y = torch.tanh(u)
        logp = (-0.5 * ((u - mean) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        logp = logp - torch.log(self.scale * (1 - y * y) + 1e-6).sum(-1)
        return y * self.scale + self.bias, logp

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
        return torch.baddbmm(self.bias, x, self.weight)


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
        x = F.relu(self.l1(x))
        x = F.relu(self.l2(x))
        return self.l3(x).squeeze(-1)
