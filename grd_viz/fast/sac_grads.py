"""SAC's update with hand-written gradients: the same losses as :mod:`grd_viz.model.losses`, the same
networks and optimizers, no autograd graph.

Why: at SAC's sizes (batch 256, 256-256 networks) autograd's bookkeeping (about 60 graph nodes a
update, their views, transposes and gradient accumulation) and its out-of-place ReLU backward are
a large share of an update (``bench/throughput.py`` prints the two side by side). What it
computes, for the batch
``(s, a, r, s', d)`` with alpha = exp(log alpha):

- J_Q = sum_i mean_b (Q_i(s, a) - y)^2 with y = r + gamma (1 - d) (min_i Q'_i(s', a') - alpha log pi(a'|s')),
  a' ~ pi(s'); then the critics' Adam step;
- J_pi = mean_b (alpha log pi(a~|s) - min_i Q_i(s, a~)) on the updated critics, a~ = tanh(mu + sigma eps)
  scaled to the action bounds; its gradient reaches the actor through a~ and log pi;
- J_alpha = -mean_b log alpha (log pi(a~|s) + target entropy), log pi taken as a constant;
  the actor's and the temperature's Adam steps in one fused call, then the Polyak step.

The order, the noise drawn and the optimizer states are those of ``SAC.update_autograd`` (the
reference, through autograd and ``grd_viz.model.losses``); ``tests/test_sac.py`` checks parameters,
optimizer states and metrics against it to float32 rounding.

The gradients come from two pure functions, :func:`critic_part` (everything up to the critics'
Adam step) and :func:`actor_part` (J_pi and J_alpha on the updated critics), which return them
rather than set them. Eagerly, the update runs the two with ``adam_step`` between them: the
reference. Compiled (``compiled=True``, the trainer's default, ``--compile``), the whole update,
:func:`whole_update` (both parts, the three Adam steps written out on the optimizers' own state
tensors, the Polyak step), is one ``torch.compile`` program: inductor fuses the small elementwise
ops (the squashed Gaussian and its backward, the targets, biases, ReLUs, Adam) into C++ loops
around the same GEMMs, and the small products (the critics' first layers, the actor's last layer
and its gradient, the critics' gradient on the action) become loops too (``gemm.as_loop``), for
some seconds of compiling once per process. On the CPU the program
calls its kernels from inductor's C++ wrapper (``CompiledPart.cpp_wrapper``), so no Python runs
between them. Where compiling fails (no C++ compiler, ...) the update says so once and runs
eagerly.
"""

from __future__ import annotations

import numpy as np
import torch

from grd_viz.fast import compiling, gemm
from grd_viz.fast.compiling import CompiledPart
from grd_viz.fast.optim import AdamSlots, adam_in_graph, adam_slots, adam_step
from grd_viz.model.networks import LOG_STD_SPAN, MLP, TwinCritic


def _relu_grad_(g: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """ReLU's backward in place on g: g where y > 0, else 0 (autograd's threshold_backward)."""
    return torch.ops.aten.threshold_backward.grad_input(g, y, 0.0, grad_input=g)


# ---------------------------------------------------------------- the MLP (actor) -------------
def mlp_forward(net: MLP, x: torch.Tensor):
    """FC-ReLU-FC-ReLU-FC on (B, in) -> (output, what the backward needs)."""
    l1, l2, l3 = net.fc1, net.fc2, net.out
    h1 = gemm.addmm(l1.bias, x, l1.weight.t(), relu=True)
    h2 = gemm.addmm(l2.bias, h1, l2.weight.t(), relu=True)
    return gemm.addmm(l3.bias, h2, l3.weight.t()), (x, h1, h2)


def mlp_backward(net: MLP, cache, g: torch.Tensor) -> list[torch.Tensor]:
    """The gradients of ``net``'s parameters (in ``net.parameters()`` order) for the output gradient g."""
    x, h1, h2 = cache
    l2, l3 = net.fc2, net.out
    g_w3, g_b3 = gemm.mm(g.t(), h2), g.sum(0)
    g2 = _relu_grad_(gemm.mm(g, l3.weight), h2)
    g_w2, g_b2 = gemm.mm(g2.t(), h1), g2.sum(0)
    g1 = _relu_grad_(gemm.mm(g2, l2.weight), h1)
    return [gemm.mm(g1.t(), x), g1.sum(0), g_w2, g_b2, g_w3, g_b3]


# ---------------------------------------------------------------- the twin critics -----------
# Two forms of one computation. Stacked: one bmm a layer over the (2, B, .) activations, the form
# for a GPU and for the plain products. Member by member: where oneDNN's products serve the
# critics (``gemm.fused``), each member's product is a call of its own that writes its own buffer,
# and stacking the two would copy every hidden layer; the members' activations stay apart, and only
# the parameter gradients are stacked, for Adam.
MEMBERS = True
"""Whether the twin critics run member by member where oneDNN's products serve them (else
stacked everywhere; ``bench/throughput.py`` times the two side by side)."""


def twin_forward(critic: TwinCritic, x: torch.Tensor):
    """Both Q networks on (B, in) -> ((2, B), what the backward needs)."""
    l1, l2, l3 = critic.l1, critic.l2, critic.l3
    if MEMBERS and gemm.fused(x, l1.weight[0]):
        h1 = [gemm.addmm(l1.bias[i, 0], x, l1.weight[i], relu=True) for i in range(2)]
        h2 = [gemm.addmm(l2.bias[i, 0], h1[i], l2.weight[i], relu=True) for i in range(2)]
        q = torch.stack([torch.mv(h2[i], l3.weight[i, :, 0]) for i in range(2)]) + l3.bias[:, 0]
        return q, (x, h1, h2)
    xe = x.expand(2, -1, -1)
    h1 = gemm.bmm(xe, l1.weight, l1.bias, relu=True)
    h2 = gemm.bmm(h1, l2.weight, l2.bias, relu=True)
    return gemm.bmm(h2, l3.weight, l3.bias).squeeze(-1), (xe, h1, h2)


def twin_backward(critic: TwinCritic, cache, g: torch.Tensor, weights: bool = True, input_from: int | None = None):
    """For the gradient g (2, B) of the Q values: (the critics' parameter gradients in
    ``critic.parameters()`` order, or None unless ``weights``; the gradient of the input's columns
    ``input_from:`` summed over the two critics, or None unless ``input_from`` is given)."""
    if isinstance(cache[1], list):
        return _twin_backward_members(critic, cache, g, weights, input_from)
    xe, h1, h2 = cache
    g = g.unsqueeze(-1)
    l1, l2, l3 = critic.l1, critic.l2, critic.l3
    grads = None
    if weights:
        g_w3, g_b3 = gemm.bmm(h2.transpose(1, 2), g), g.sum(1, keepdim=True)
    g2 = _relu_grad_(g * l3.weight.transpose(1, 2), h2)  # an outer product: a bmm with inner dim 1 is far slower
    if weights:
        g_w2, g_b2 = gemm.bmm(h1.transpose(1, 2), g2), g2.sum(1, keepdim=True)
    g1 = _relu_grad_(gemm.bmm(g2, l2.weight.transpose(1, 2)), h1)
    if weights:
        grads = [gemm.bmm(xe.transpose(1, 2), g1), g1.sum(1, keepdim=True), g_w2, g_b2, g_w3, g_b3]
    g_in = None
    if input_from is not None:
        g_in = gemm.bmm(g1, l1.weight[:, input_from:, :].transpose(1, 2)).sum(0)
    return grads, g_in


def _twin_backward_members(critic: TwinCritic, cache, g: torch.Tensor, weights: bool, input_from: int | None):
    """:func:`twin_backward` on the member-by-member form's cache."""
    x, h1, h2 = cache
    l1, l2, l3 = critic.l1, critic.l2, critic.l3
    xt = x.t().contiguous() if weights else None  # the two first-layer weight gradients' left factor
    per, g_in = [], None
    for i in range(2):
        g2 = _relu_grad_(g[i][:, None] * l3.weight[i].t(), h2[i])  # an outer product, as above
        g1 = _relu_grad_(gemm.mm(g2, l2.weight[i].t()), h1[i])
        if weights:
            per.append([gemm.mm(xt, g1), g1.sum(0, keepdim=True), gemm.mm(h1[i].t(), g2), g2.sum(0, keepdim=True),
                        torch.mv(h2[i].t(), g[i])[:, None], g[i].sum().view(1, 1)])
        if input_from is not None:
            part = gemm.mm(g1, l1.weight[i, input_from:].t())
            g_in = part if g_in is None else g_in + part
    grads = [torch.stack([a, b]) for a, b in zip(*per)] if weights else None
    return grads, g_in


# ---------------------------------------------------------------- the squashed Gaussian -------
# forward: Actor.squash (the one formula, shared with the autograd path)
def squash_backward(actor, cache, g_action: torch.Tensor, g_logp: torch.Tensor | float) -> torch.Tensor:
    """The gradient of the net output (B, 2 d_a) through ``Actor.squash`` (its ``cache``) from those
    of the action and of log pi (a scalar when it is the same for every sample)."""
    t, std, eps, y, den = cache
    if torch.is_tensor(g_logp) and g_logp.dim():
        g_logp = g_logp[:, None]
    g_y = g_action * actor.scale + g_logp * (2 * actor.scale * y) / den       # d/dy of -log(den)
    g_u = g_y * (1 - y * y)
    g_raw = (g_u * std * eps - g_logp) * LOG_STD_SPAN * (1 - t * t)          # log std: via sigma and -log std
    return torch.cat([g_u, g_raw], dim=-1)


# ---------------------------------------------------------------- the two parts ---------------
def critic_part(sac, obs, act, reward, next_obs, done, eps):
    """J_Q's gradients on the critics (before their Adam step), with the actor's pass on s' and s
    (for the target and for J_pi: its weights do not change between the two) in one 512-row pass.
    ``eps`` (2B, d_a): the noise of s' then of s. Returns (critic grads, J_Q, mean Q, alpha, what
    :func:`actor_part` needs)."""
    actor, critic = sac.actor, sac.critic
    n = obs.shape[0]
    alpha = sac.log_alpha.exp()
    out, a_cache = mlp_forward(actor.net, torch.cat([next_obs, obs], dim=0))
    acts, logps, s_cache = actor.squash(out, eps)
    next_act, pi, next_logp, logp = acts[:n], acts[n:], logps[:n], logps[n:]
    next_q, _ = twin_forward(sac.critic_target, torch.cat([next_obs, next_act], dim=-1))
    target = reward + sac.gamma * (1.0 - done) * (next_q.min(dim=0).values - alpha * next_logp)

    q, cache = twin_forward(critic, torch.cat([obs, act], dim=-1))
    err = q - target
    l_q = (err * err).mean(dim=1).sum()
    grads, _ = twin_backward(critic, cache, err * (2.0 / n))
    # the s half of the actor's pass, for the backward of J_pi
    keep = (pi, logp, tuple(c[n:] for c in a_cache), tuple(c[n:] for c in s_cache))
    return grads, l_q, q.mean(), alpha, keep


def actor_part(sac, obs, alpha, keep):
    """J_pi's gradients on the actor through the updated critics (whose weights take none), and
    J_alpha's on log alpha. Returns (actor grads, log-alpha grad, J_pi, J_alpha, entropy)."""
    actor, critic = sac.actor, sac.critic
    pi, logp, a_half, s_half = keep
    n, d_s = obs.shape
    q_pi, c_cache = twin_forward(critic, torch.cat([obs, pi], dim=-1))
    q_min, which = q_pi.min(dim=0)
    l_pi = (alpha * logp - q_min).mean()
    g_q = torch.zeros_like(q_pi).scatter_(0, which[None], -1.0 / n)  # min's gradient goes to the smaller Q
    _, g_pi = twin_backward(critic, c_cache, g_q, weights=False, input_from=d_s)
    grads = mlp_backward(actor.net, a_half, squash_backward(actor, s_half, g_pi, alpha / n))
    shifted = logp + sac.target_entropy
    l_a = -(sac.log_alpha * shifted).mean()
    return grads, -shifted.mean(), l_pi, l_a, -logp.mean()


CRITIC_PART = CompiledPart(critic_part, "SAC's update")
ACTOR_PART = CompiledPart(actor_part, "SAC's update")


def _polyak(sac) -> None:
    """The target critics' Polyak step (it reads only the critics, so it may follow their Adam step)."""
    torch._foreach_lerp_(list(sac.critic_target.parameters()), list(sac.critic.parameters()), sac.tau)


def _metrics(l_q, q_mean, l_pi, entropy, l_a, alpha, reward) -> dict[str, torch.Tensor]:
    """The update's metrics (``SAC.update_autograd``'s), the batch's mean reward among them."""
    return {"loss/critic": l_q, "sac/q": q_mean, "loss/actor": l_pi, "sac/entropy": entropy,
            "loss/alpha": l_a, "sac/alpha": alpha, "sac/reward": reward.mean()}


def noise(sac, obs) -> torch.Tensor:
    """The actor's noise for s' then for s, (2B, d_a): two draws, in ``SAC.update_autograd``'s
    order and shapes."""
    n, d_a = obs.shape[0], sac.actor.scale.shape[-1]
    return torch.cat([torch.randn(n, d_a, device=obs.device), torch.randn(n, d_a, device=obs.device)], dim=0)


def whole_update(sac, obs, act, reward, next_obs, done, critic_slots: list[AdamSlots], actor_slots: list[AdamSlots]):
    """The whole update as one function of tensors: the actor's noise (:func:`noise`),
    :func:`critic_part`, the critics' Adam step and the Polyak step, :func:`actor_part` on the
    updated critics, the actor's and the temperature's Adam steps, each Adam step written out
    (``optim.adam_in_graph``) on the optimizers' own state tensors with the groups' ``scalars``
    (``optim.adam_slots`` writes them for the step; None on a GPU). Compiled, it is one
    program with no Python between its ops, the noise drawn in it by aten's own sampler (the
    eager draws' numbers: ``CompiledPart``). Returns the metrics."""
    eps = noise(sac, obs)
    grads, l_q, q_mean, alpha, keep = critic_part(sac, obs, act, reward, next_obs, done, eps)
    adam_in_graph(critic_slots[0], grads)
    _polyak(sac)  # beside the critics' Adam step, so inductor writes both in one loop
    grads, g_alpha, l_pi, l_a, entropy = actor_part(sac, obs, alpha, keep)
    adam_in_graph(actor_slots[0], grads)
    adam_in_graph(actor_slots[1], [g_alpha])
    return _metrics(l_q, q_mean, l_pi, entropy, l_a, alpha, reward)


WHOLE_UPDATE = CompiledPart(whole_update, "SAC's update", whole=True, cpp_wrapper=True)


# ---------------------------------------------------------------- acting ---------------------
def action(sac, obs, mask, out) -> None:
    """The actor's stochastic action for one observation ``obs`` (d_s,), float32, with the
    policy's input mask (d_s,) or None: the mask, the net, the noise drawn as ``Actor.sample``
    draws it, the squashed action written into ``out`` (d_a,)."""
    x = obs[None] if mask is None else obs[None] * mask
    h, _ = mlp_forward(sac.actor.net, x)
    eps = torch.randn(1, h.shape[-1] // 2, device=h.device)
    out.copy_(sac.actor.squash(h, eps, with_logp=False)[0][0])


ACTION = CompiledPart(action, "SAC's action", cpp_wrapper=True)


class _ActionIO:
    """:func:`act`'s numpy arrays for the observation and the action, and the tensors that share
    their memory: the program reads and writes them, and no torch op runs outside it."""

    def __init__(self, obs_dim: int, act_dim: int):
        self.obs, self.act = np.zeros(obs_dim, np.float32), np.zeros(act_dim, np.float32)
        self.obs_t, self.act_t = torch.from_numpy(self.obs), torch.from_numpy(self.act)

    def __reduce__(self):  # a copy (deepcopy, pickle) makes arrays and views of its own: a copy
        return _ActionIO, (self.obs.shape[0], self.act.shape[0])  # of each would share no memory


def act(sac, obs: np.ndarray, mask: torch.Tensor | None) -> np.ndarray:
    """:func:`action` for ``sac`` on the CPU, compiled (eagerly where ``sac.compiled`` is off or
    its compile fails), without grad: the action as a new float32 array. Acting runs once per
    env step, right after an update's program, where each eager op, a dispatch with its data out
    of the caches, costs more than the action's arithmetic; so the observation's cast is numpy's
    and the program writes the action into an array of its own."""
    io = sac.__dict__.get("_action_io")
    if io is None:
        io = sac.__dict__["_action_io"] = _ActionIO(sac.actor.net.fc1.in_features, sac.actor.scale.shape[-1])
    if np.shape(obs) != io.obs.shape:  # before the program: a failed call would turn its compile off
        raise ValueError(f"an observation of shape {np.shape(obs)}: the policy takes one of shape {io.obs.shape}")
    io.obs[:] = obs
    grad = torch.is_grad_enabled()
    torch.set_grad_enabled(False)
    try:
        ACTION(sac, io.obs_t, mask, io.act_t)
    finally:
        torch.set_grad_enabled(grad)
    return io.act.copy()


# ---------------------------------------------------------------- the update -----------------
def update(sac, obs, act, reward, next_obs, done) -> dict[str, torch.Tensor]:
    """One SAC update of ``sac`` (a :class:`grd_viz.learn.sac.SAC`); returns the metrics of
    ``SAC.update_autograd``. While ``sac.compiled`` is true it runs as one compiled program
    (:func:`whole_update`); eagerly, as the two parts with ``adam_step`` between them (the
    reference the compiled program is tested against). Runs without grad."""
    grad = torch.is_grad_enabled()
    torch.set_grad_enabled(False)  # called, not entered: no context object between two programs
    try:
        if sac.compiled and compiling.WHOLE:
            slots = adam_slots(sac.opt_critic, sac.opt_actor, sac.opt_alpha)  # one group each
            if slots is not None and len(slots) == 3:
                out = WHOLE_UPDATE(sac, obs, act, reward, next_obs, done, slots[:1], slots[1:])
                if out is not None:
                    return out
        eps = noise(sac, obs)
        grads, l_q, q_mean, alpha, keep = CRITIC_PART(sac, obs, act, reward, next_obs, done, eps)
        for p, g in zip(sac.critic.parameters(), grads):
            p.grad = g
        adam_step(sac.opt_critic)

        grads, g_alpha, l_pi, l_a, entropy = ACTOR_PART(sac, obs, alpha, keep)
        for p, g in zip(sac.actor.parameters(), grads):
            p.grad = g
        sac.log_alpha.grad = g_alpha
        adam_step(sac.opt_actor, sac.opt_alpha)

        _polyak(sac)
        return _metrics(l_q, q_mean, l_pi, entropy, l_a, alpha, reward)
    finally:
        torch.set_grad_enabled(grad)
