"""GRD's generative model step with hand-written gradients: the same losses as
``GRD.update_autograd`` (L_rew on M trajectories, L_dyn on N transitions, through the
straight-through masks of phi_cau), no autograd graph for the big part.

Why: at HalfCheetah's sizes about half the step is the six 256-wide GEMMs and the rest is
elementwise passes over (4000-4352, 256) activations (ReLU backwards, bias sums, the masks, the
mixture likelihood) and autograd's nodes around them. Written out as one pure
function, :func:`model_part`, it runs through ``torch.compile`` (``TrainConfig.compile``), which
fuses each ReLU backward with the copies the products need and the likelihood's forward and
backward into a few loops around the same GEMMs (phi_dyn's 9-output last layer and its gradient
are loops too: ``gemm.as_loop``); the bias gradients come out of products
(a column of ones in the first layers, :func:`_column_sums` in the 256-wide ones). L_sp's
gradient on the logits is written out too. The trainer's step, compiled, is one program
(:func:`step_whole`: the SAC batch's c^{s->pi} and r~, the model step and its Adam step);
eagerly, :func:`step_part` then ``adam_step``, the reference.

What it computes, for the straight-through masks m = [l0 - l1 + noise > 0] (gradient: that of
sigmoid((l0 - l1 + noise) / tau); ``causal.st_forward`` / ``st_backward``, as the autograd path uses):

- phi_rew on x = [c^{s->r} * s, c^{a->r} * a] per trajectory step; L_rew (``reward_loss``);
- phi_dyn with its first layer folded per target (``MDNDynamics.forward``); L_dyn = -mean log p
  of s' under the 3-component mixture, log std clamped as the forward does.

The noise is drawn in ``CausalStructure.sample``'s order (s2r, a2r, s2s, a2s), so with the same
seed the masks are those of the reference; ``tests/test_grd_grads.py`` checks every gradient and
loss against autograd.
"""

from __future__ import annotations

import torch

from grd_viz.fast import compiling, gemm
from grd_viz.fast.compiling import CompiledPart
from grd_viz.fast.optim import AdamSlots, adam_in_graph, adam_slots, adam_step
from grd_viz.model.causal import logistic_from_uniform, st_backward, st_forward
from grd_viz.model.losses import edge_weights, sparsity_loss, sparsity_terms
from grd_viz.model.networks import HALF_LOG_2PI, MDN_LOG_STD_MAX, MDN_LOG_STD_MIN


def _mask(logits: torch.Tensor, u: torch.Tensor, tau: float):
    """The hard sample from uniforms u (shape (*batch, *edges)) and its z (``causal.st_forward``)."""
    return st_forward(logits, logistic_from_uniform(u), tau)


def _mask_backward(g_mask: torch.Tensor, z: torch.Tensor, tau: float, edge_dims: int) -> torch.Tensor:
    """The logits' gradient (*edges, 2) from the hard sample's (summed over the batch dims)."""
    return st_backward(g_mask, z, tau, g_mask.dim() - edge_dims)


def _linear_relu(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """relu(x w^T + b): oneDNN's one call where it is the faster (``gemm.addmm``), else the bias
    added in the ReLU's loop, written ``- (-b)`` because inductor turns ``mm + b`` back into
    ``addmm``, which first copies the bias over the whole output; the result is the same to the bit."""
    if gemm.fused(x, w.t()):
        return gemm.addmm(b, x, w.t(), relu=True)
    return torch.relu(torch.mm(x, w.t()) - (-b))


def reward(grd, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
    """r~ = phi_rew([c^{s->r} * s, c^{a->r} * a]) under the reward edges in use (``GRD.reward``)
    through this module's products: inside a compiled program the networks' own layers are MKL's
    products (``grd_viz.fast.gemm``). ``GRD.score``, the networks' differentiable form, gives the
    same r~ to float32 rounding."""
    net = grd.reward_model.net
    s2r, a2r = grd.reward_edges()
    lead = obs.shape[:-1]
    x = torch.cat([obs * s2r, act * a2r], dim=-1).reshape(-1, obs.shape[-1] + act.shape[-1])
    h = _linear_relu(_linear_relu(x, net.fc1.weight, net.fc1.bias), net.fc2.weight, net.fc2.bias)
    return (torch.mv(h, net.out.weight[0]) + net.out.bias).reshape(lead)


def _relu_back(g: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return torch.where(y > 0, g, torch.zeros_like(g))


def _column_sums(g: torch.Tensor) -> torch.Tensor:
    """``g.sum(0)`` of a (rows, out) gradient, a layer's bias gradient, as the product 1^T g.
    Inductor writes a column sum as a loop down each 16-column strip of all the rows, which at
    GRD's thousands of rows is slower than the product's one pass over them. The product gives
    the same bits at every thread count (MKL under the package's ``MKL_CBWR``)."""
    return torch.mm(torch.ones((1, g.shape[0]), dtype=g.dtype, device=g.device), g).view(-1)


def _reward_part(grd, obs, act, valid, returns, u_s, u_a, tau: float, form: str):
    """L_rew and the gradients of phi_rew's parameters and of the s2r, a2r logits."""
    causal, net = grd.causal, grd.reward_model.net
    w1, b1, w2, b2, w3, b3 = (net.fc1.weight, net.fc1.bias, net.fc2.weight, net.fc2.bias, net.out.weight, net.out.bias)
    m, t_len = valid.shape
    d_s = obs.shape[-1]
    ms, zs = _mask(causal.s2r, u_s, tau)
    ma, za = _mask(causal.a2r, u_a, tau)
    # the first layer's bias as a last input column of ones, [x, 1] [w1, b1]^T: nothing adds it
    # forward (inductor's addmm first copies a bias over the whole output) and the weight
    # gradient's GEMM gives its gradient (no sum over the rows)
    ones = torch.ones_like(valid)[..., None]
    x = torch.cat([obs * ms, act * ma, ones], dim=-1).reshape(m * t_len, -1)
    h1 = gemm.mm(x, torch.cat([w1, b1[:, None]], dim=1).t(), relu=True)
    h2 = _linear_relu(h1, w2, b2)
    pred = (torch.mv(h2, w3[0]) + b3).view(m, t_len)

    lengths = valid.sum(dim=1)
    total = (pred * valid).sum(dim=1)
    err = (returns - total) / lengths if form == "mean" else returns - total
    loss = (err * err).mean()

    g_total = -2.0 * err / m
    if form == "mean":
        g_total = g_total / lengths
    g_pred = (g_total[:, None] * valid).reshape(-1)                 # (M T,)
    g_w3, g_b3 = torch.mv(h2.t(), g_pred)[None], g_pred.sum()[None]
    g2 = _relu_back(g_pred[:, None] * w3, h2)
    g_w2, g_b2 = gemm.mm(g2.t(), h1), _column_sums(g2)
    g1 = _relu_back(gemm.mm(g2, w2), h1)
    g_w1b = gemm.mm(x.t(), g1).t()                                  # (x^T g)^T: faster than g^T x for this shape
    g_w1, g_b1 = g_w1b[:, :-1].contiguous(), g_w1b[:, -1].contiguous()
    g_x = gemm.mm(g1, w1).view(m, t_len, -1)  # 23 columns: with MKL's kernel, as its transpose (gemm.TALL)
    g_ms, g_ma = g_x[..., :d_s] * obs, g_x[..., d_s:] * act
    if zs.dim() == 1:  # one mask for the whole batch ('batch' sampling)
        g_ms, g_ma = g_ms.sum(dim=(0, 1)), g_ma.sum(dim=(0, 1))
    g_s2r, g_a2r = _mask_backward(g_ms, zs, tau, 1), _mask_backward(g_ma, za, tau, 1)
    return loss, [g_w1, g_b1, g_w2, g_b2, g_w3, g_b3], g_s2r, g_a2r


def _dynamics_part(grd, obs, act, next_obs, u_ss, u_as, tau: float):
    """L_dyn and the gradients of phi_dyn's parameters and of the s2s, a2s logits."""
    causal, dyn = grd.causal, grd.dynamics
    net = dyn.net
    w1, b1, w2, b2, w3, b3 = (net.fc1.weight, net.fc1.bias, net.fc2.weight, net.fc2.bias, net.out.weight, net.out.bias)
    n, d_s = obs.shape
    d_a, k = act.shape[-1], dyn.k
    s2s, z_ss = _mask(causal.s2s, u_ss, tau)                          # (source, target)
    a2s, z_as = _mask(causal.a2s, u_as, tau)
    # the folded first layer (MDNDynamics.forward): one weight per target, the one-hot as a bias
    w_s, w_a, w_e = w1.split([d_s, d_a, d_s], dim=1)
    ws_t, wa_t = w_s.t(), w_a.t()                                     # (d_s, H), (d_a, H)
    wf = torch.cat([s2s[:, :, None] * ws_t[:, None, :], a2s[:, :, None] * wa_t[:, None, :]], dim=0)
    # the per-target bias as the folded weight's last row against a column of ones, as in phi_rew
    xin = torch.cat([obs, act, torch.ones_like(obs[:, :1])], dim=-1)
    wfb = torch.cat([wf.reshape(d_s + d_a, -1), (w_e.t() + b1).reshape(1, -1)], dim=0)
    h1 = gemm.mm(xin, wfb, relu=True)                                # (N, d_s H)
    h1r = h1.view(n * d_s, -1)
    h2 = _linear_relu(h1r, w2, b2)
    out = gemm.addmm(b3, h2, w3.t()).view(n, d_s, 3 * k)
    logit, mean, ls_raw = out.split(k, dim=-1)

    # the mixture's log-likelihood (MDNDynamics.log_prob on the clamped log std)
    ls = ls_raw.clamp(MDN_LOG_STD_MIN, MDN_LOG_STD_MAX)
    inv = torch.exp(-ls)
    z = (next_obs[..., None] - mean) * inv
    log_pi = torch.log_softmax(logit, dim=-1)
    a = log_pi + (-0.5 * z * z - ls - HALF_LOG_2PI)
    lp = torch.logsumexp(a, dim=-1)                                   # (N, d_s)
    loss = -lp.mean()

    g_a = torch.exp(a - lp[..., None]) * (-1.0 / lp.numel())         # responsibilities * d loss / d lp
    g_logit = g_a - torch.exp(log_pi) * g_a.sum(dim=-1, keepdim=True)
    g_mean = g_a * z * inv
    inside = (ls_raw >= MDN_LOG_STD_MIN) & (ls_raw <= MDN_LOG_STD_MAX)
    g_ls = torch.where(inside, g_a * (z * z - 1), torch.zeros_like(g_a))
    g_out = torch.cat([g_logit, g_mean, g_ls], dim=-1).view(n * d_s, 3 * k)
    g_w3, g_b3 = gemm.mm(g_out.t(), h2), g_out.sum(0)
    g2 = _relu_back(gemm.mm(g_out, w3), h2)
    g_w2, g_b2 = gemm.mm(g2.t(), h1r), _column_sums(g2)
    g1 = _relu_back(gemm.mm(g2, w2), h1r).view(n, -1)               # (N, d_s H)
    g_wfb = gemm.mm(xin.t(), g1)
    g_wf = g_wfb[:-1].view(d_s + d_a, d_s, -1)                         # (source, target, H)
    g_bias = g_wfb[-1].view(d_s, -1)                                  # (target, H)
    g_ws_t = (s2s[:, :, None] * g_wf[:d_s]).sum(1)
    g_wa_t = (a2s[:, :, None] * g_wf[d_s:]).sum(1)
    g_w1 = torch.cat([g_ws_t.t(), g_wa_t.t(), g_bias.t()], dim=1)
    g_b1 = g_bias.sum(0)
    g_s2s = _mask_backward((g_wf[:d_s] * ws_t[:, None, :]).sum(-1), z_ss, tau, 2)
    g_a2s = _mask_backward((g_wf[d_s:] * wa_t[:, None, :]).sum(-1), z_as, tau, 2)
    return loss, [g_w1, g_b1, g_w2, g_b2, g_w3, g_b3], g_s2s, g_a2s


def _sparsity_grads(grd, gates, reward_scale) -> dict[str, torch.Tensor]:
    """L_sp's gradient on each logit tensor (``losses.sparsity_loss``, with the per-edge lambdas
    of ``losses.edge_weights``). Per edge with p = P(exists) = softmax(l)[0]: 'ce' penalises
    -log P(absent), whose gradient is (p, -p); 'l1' penalises p, (p (1 - p), -p (1 - p))."""
    logits = grd.causal.logits()
    weights = edge_weights(logits, grd.lambdas, grd.sp.reduce, gates, reward_scale)
    out = {}
    for name, l in logits.items():
        p = torch.softmax(l, dim=-1)[..., 0]
        g = (p if grd.sp.form == "ce" else p * (1 - p)) * weights[name]
        out[name] = torch.stack([g, -g], dim=-1)
    return out


def model_part(grd, traj_obs, traj_act, valid, returns, target_var, obs, act, next_obs, u_s2r, u_a2r, u_s2s, u_a2s):
    """(L_rew, L_dyn, L_sp's metrics, phi_rew's gradients, phi_dyn's, and the logits' {name: gradient})."""
    cfg = grd.cfg
    tau = cfg.gumbel_tau
    l_rew, g_rew, g_s2r, g_a2r = _reward_part(grd, traj_obs, traj_act, valid, returns, u_s2r, u_a2r, tau,
                                              cfg.reward_loss_form)
    l_dyn, g_dyn, g_s2s, g_a2s = _dynamics_part(grd, obs, act, next_obs, u_s2s, u_a2s, tau)
    terms = sparsity_terms(grd.sp, l_rew, l_dyn, target_var, cfg.reward_gate, cfg.dynamics_gate)
    _, m_sp = sparsity_loss(grd.causal.logits(), grd.lambdas, grd.sp.form, grd.sp.reduce, **terms)
    g_sp = _sparsity_grads(grd, terms["gates"], terms["reward_scale"])
    g_logits = {"s2r": g_s2r, "a2r": g_a2r, "s2s": g_s2s, "a2s": g_a2s}
    return l_rew, l_dyn, m_sp, g_rew, g_dyn, {k: g + g_sp[k] for k, g in g_logits.items()}


def step_part(grd, traj_obs, traj_act, valid, returns, target_var, obs, act, next_obs, u_s2r, u_a2r, u_s2s, u_a2s):
    """``(policy mask, reward, *model_part)``: the SAC batch's c^{s->pi} and r~ from the model
    before the step (Algorithm 1, lines 149-151), then the step's losses and gradients, in one
    graph: one compiled call fewer than the two small forwards as a graph of their own."""
    mask, reward = grd.policy_mask(), grd.reward(obs, act, next_obs)
    return (mask, reward, *model_part(grd, traj_obs, traj_act, valid, returns, target_var, obs, act, next_obs,
                                      u_s2r, u_a2r, u_s2s, u_a2s))


# episodes of varying length change the trajectories' padded length: dynamic shapes after one
# change (here and in STEP_WHOLE)
STEP_PART = CompiledPart(step_part, "GRD's model step", dynamic=None)


def step_whole(grd, traj_obs, traj_act, valid, returns, target_var, obs, act, next_obs, u_s2r, u_a2r, u_s2s, u_a2s,
               slots: list[AdamSlots]):
    """:func:`step_part` and the Adam step of its gradients (``optim.adam_in_graph``, the two
    groups of ``GRD.opt``: the networks, then the logits at their own learning rate, with their
    ``scalars``, which ``optim.adam_slots`` writes for the step) as one function of tensors:
    compiled, one program for the mask, r~ and the whole model step. Returns ``(policy mask,
    reward, metrics)``."""
    mask, reward, l_rew, l_dyn, m_sp, g_rew, g_dyn, g_logits = step_part(
        grd, traj_obs, traj_act, valid, returns, target_var, obs, act, next_obs, u_s2r, u_a2r, u_s2s, u_a2s)
    adam_in_graph(slots[0], [*g_rew, *g_dyn])
    adam_in_graph(slots[1], [g_logits[name] for name, _ in grd.causal.named_parameters()])
    return mask, reward, {"loss/rew": l_rew, "loss/dyn": l_dyn, **m_sp}


STEP_WHOLE = CompiledPart(step_whole, "GRD's model step", dynamic=None, whole=True)


def _uniforms(grd, valid: torch.Tensor) -> list[torch.Tensor]:
    """The masks' uniforms, drawn in ``CausalStructure.sample``'s order and shapes (its
    ``logistic_noise``; the clamp and the logit are in :func:`_mask`)."""
    per_step = grd.cfg.reward_mask_sampling == "step"
    out = []
    for name, logits in grd.causal.logits().items():
        batch = tuple(valid.shape) if per_step and name in ("s2r", "a2r") else ()
        # clamped in _mask
        out.append(torch.rand((*batch, *logits.shape[:-1]), dtype=logits.dtype, device=logits.device))
    return out


def _args(grd, traj, trans) -> tuple:
    return (grd, traj.obs, traj.act, traj.valid, traj.returns, traj.target_var, trans.obs, trans.act, trans.next_obs,
            *_uniforms(grd, traj.valid))


def _apply(grd, out) -> dict[str, torch.Tensor]:
    """Set the gradients of ``model_part``'s output, take the Adam step; the step's metrics."""
    l_rew, l_dyn, m_sp, g_rew, g_dyn, g_logits = out
    with torch.no_grad():
        params = [*grd.reward_model.parameters(), *grd.dynamics.parameters(), *grd.causal.logits().values()]
        for p, g in zip(params, [*g_rew, *g_dyn, *g_logits.values()]):
            p.grad = g
    adam_step(grd.opt)
    return {"loss/rew": l_rew, "loss/dyn": l_dyn, **m_sp}


def update(grd, traj, trans) -> dict[str, torch.Tensor]:
    """One step of phi_rew, phi_dyn and phi_cau (``GRD.update_autograd``'s), run eagerly: the
    same metrics, and the gradients it stepped with left in each parameter's ``grad``. (Compiled,
    ``GRD.update`` is :func:`step`'s program, whose mask and r~ it drops.)"""
    with torch.no_grad():
        out = model_part(*_args(grd, traj, trans))
    return _apply(grd, out)


def step(grd, traj, trans):
    """``Redistributor.step``: ``(update's metrics, policy mask, reward)``, the mask and reward
    from the model before the step. While ``grd.compiled`` holds, all of it is one compiled
    program (:func:`step_whole`); eagerly, :func:`step_part` then ``adam_step``."""
    with torch.no_grad():
        args = _args(grd, traj, trans)
        slots = adam_slots(grd.opt) if grd.compiled and compiling.WHOLE else None
        if slots is not None and len(slots) == 2:
            whole = STEP_WHOLE(*args, slots)
            if whole is not None:
                mask, reward, metrics = whole
                return metrics, mask, reward
        mask, reward, *out = STEP_PART(*args)
    return _apply(grd, out), mask, reward
