"""One Adam step for several ``torch.optim.Adam`` optimizers in one fused kernel call.

``torch.optim.Adam(fused=True).step()`` spends about three times as long in Python (hooks,
grouping tensors by device, a profiler record) as in its kernel; a SAC update steps three of them
(critic, actor, temperature), a sixth of its time at batch 256 on this machine. :func:`adam_step`
does the same arithmetic (``torch._fused_adam_``: the kernel ``step()`` calls) over the parameters
of all the optimizers given, keeping their state in the optimizers themselves, so that
``state_dict()`` / ``load_state_dict()`` and checkpoints are those of the plain optimizers.
Any optimizer it cannot stand in for (not fused, AMSGrad, weight decay, ...) is stepped by its own
``step()``. ``tests/test_optim.py`` checks parameters and states bit-equal to ``step()``.

Inside a compiled update (``grd_viz.fast.compiling.WHOLE``) the fused kernel cannot be traced
(inductor has no lowering for it), so :func:`adam_in_graph` writes the same arithmetic as tensor
ops for inductor to fuse, on the optimizers' own state tensors (:func:`adam_slots`): after it the
optimizers hold the step as if ``step()`` had taken it, to float32 rounding.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

_PLAIN = {"amsgrad": False, "maximize": False, "weight_decay": 0.0, "differentiable": False,
          "capturable": False, "decoupled_weight_decay": False}
"""The Adam settings the fused call below is written for (torch.optim.Adam's defaults)."""


def _stands_in_for(opt: torch.optim.Optimizer) -> bool:
    if type(opt) is not torch.optim.Adam or not hasattr(torch, "_fused_adam_"):
        return False
    return all(g.get("fused") and not torch.is_tensor(g["lr"]) and not torch.is_tensor(g["betas"][0])
               and all(g.get(k, v) == v for k, v in _PLAIN.items())
               for g in opt.param_groups)


def _state(opt: torch.optim.Optimizer, p: torch.Tensor) -> dict:
    """``opt``'s state of ``p``, made as Adam makes it where it is missing (fused: a float32 step
    counter on p's device)."""
    state = opt.state[p]
    if not state:
        state["step"] = torch.tensor(0.0, dtype=torch.float32, device=p.device)
        state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
    return state


def adam_step(*optimizers: torch.optim.Optimizer) -> None:
    """``opt.step()`` for each optimizer: the same parameters, states and step counts after it."""
    groups: dict[tuple, tuple[list, ...]] = {}
    for opt in optimizers:
        if not _stands_in_for(opt):
            opt.step()
            continue
        for g in opt.param_groups:
            key = (g["lr"], g["betas"][0], g["betas"][1], g["eps"], g["params"][0].device if g["params"] else None)
            lists = groups.setdefault(key, ([], [], [], [], []))
            for p in g["params"]:
                if p.grad is None:
                    continue
                if p.grad.is_sparse or p.device.type not in ("cpu", "cuda") or p.dtype != torch.float32:
                    raise ValueError("adam_step: dense float32 CPU or CUDA parameters only")
                grad = p.grad
                if grad.stride() != p.stride():  # the fused kernel walks memory in p's layout (a
                    grad = torch.empty_like(p).copy_(grad)  # transposed grad is silently misread)
                state = _state(opt, p)
                for lst, t in zip(lists, (p, grad, state["exp_avg"], state["exp_avg_sq"], state["step"])):
                    lst.append(t)
    for (lr, beta1, beta2, eps, _), (params, grads, exp_avgs, exp_avg_sqs, steps) in groups.items():
        if not params:
            continue
        torch._foreach_add_(steps, 1)
        torch._fused_adam_(params, grads, exp_avgs, exp_avg_sqs, [], steps, amsgrad=False, lr=lr, beta1=beta1,
                           beta2=beta2, weight_decay=0.0, eps=eps, maximize=False, grad_scale=None, found_inf=None)


def zero_grad(*optimizers: torch.optim.Optimizer) -> None:
    """``opt.zero_grad(set_to_none=True)`` without its per-call hooks and profiler record."""
    for opt in optimizers:
        for g in opt.param_groups:
            for p in g["params"]:
                p.grad = None


# ---------------------------------------------------------------- Adam inside a compiled update -----
class AdamSlots(NamedTuple):
    """One parameter group of a ``torch.optim.Adam``, as tensors a compiled update takes in: its
    parameters and their moments and step counters (the optimizer's own state tensors, so the
    update's writes are the optimizer's state), the group's constants, and on the CPU the step's
    two scalars (:func:`adam_slots` writes them)."""

    params: list[torch.Tensor]
    exp_avgs: list[torch.Tensor]
    exp_avg_sqs: list[torch.Tensor]
    steps: list[torch.Tensor]
    lr: float
    beta1: float
    beta2: float
    eps: float
    scalars: torch.Tensor | None
    """(2,) float32: ``lr / (1 - beta1^t)`` and ``sqrt(1 - beta2^t)`` for the step t about to be
    taken, as :func:`adam_slots` last wrote them; None on a GPU."""


def _group_slots(opt: torch.optim.Optimizer, g: dict) -> tuple[AdamSlots, tuple | None]:
    """A group's slots, and on the CPU the numpy views of its scalars and first step counter
    through which :func:`_next_scalars` writes and reads them without a torch call."""
    states = [_state(opt, p) for p in g["params"]]
    steps = [st["step"] for st in states]
    scalars = views = None
    if steps and steps[0].device.type == "cpu":
        scalars = torch.zeros(2, dtype=torch.float32)
        views = (scalars.numpy(), steps[0].numpy())
    slots = AdamSlots(list(g["params"]), [st["exp_avg"] for st in states], [st["exp_avg_sq"] for st in states],
                      steps, float(g["lr"]), float(g["betas"][0]), float(g["betas"][1]), float(g["eps"]), scalars)
    return slots, views


def adam_slots(*optimizers: torch.optim.Optimizer) -> list[AdamSlots] | None:
    """Each group of the optimizers as :class:`AdamSlots`, their states made as Adam makes them
    where they are missing, with their ``scalars`` written for the step about to be taken
    (:func:`_next_scalars`); None if an optimizer is not one :func:`adam_step` stands in for.
    Kept on the optimizer until its state dict is replaced (``load_state_dict``): the groups'
    settings are read when the slots are made, so a change of them (a new learning rate) takes
    effect when the state is next loaded."""
    out: list[AdamSlots] = []
    views: list[tuple | None] = []
    for opt in optimizers:
        kept = opt.__dict__.get("_grd_viz_slots")
        if kept is None or kept[0] is not opt.state:
            if not _stands_in_for(opt):
                return None
            made = [_group_slots(opt, g) for g in opt.param_groups]
            kept = (opt.state, [m[0] for m in made], [m[1] for m in made])
            opt._grd_viz_slots = kept  # type: ignore[attr-defined]
        out.extend(kept[1])
        views.extend(kept[2])
    _next_scalars(out, views)
    return out


def _next_scalars(slots: list[AdamSlots], views: list[tuple | None]) -> None:
    """Write each group's ``scalars`` for the step about to be taken, computed in double precision
    (as the fused kernel computes them) from the group's step counter. Handed into a compiled
    update as inputs, they are read once per loop: computed in the graph, inductor evaluates the
    two powers once per vector of each parameter's loop, which costs more than the rest of Adam's
    arithmetic. (Tensors, not floats: a float argument recompiles at every new value. Written
    through numpy views, so that no torch call runs for them between two updates.) A group on a
    GPU has none (reading its counter would wait for the device; there :func:`adam_in_graph`
    computes them in the graph)."""
    for g, v in zip(slots, views):
        if v is not None:
            out, step = v
            t = float(step) + 1.0
            out[0] = g.lr / (1.0 - g.beta1 ** t)
            out[1] = math.sqrt(1.0 - g.beta2 ** t)


def adam_in_graph(slots: AdamSlots, grads: list[torch.Tensor]) -> None:
    """Adam's step on one group, written as tensor ops for a compiled update to fuse: the
    arithmetic of ``torch._fused_adam_`` (what :func:`adam_step` calls), the same states after it
    to float32 rounding. Elementwise only, so no thread count changes a bit of it. The bias
    corrections are ``slots.scalars``, as :func:`adam_slots` wrote them for this step; where there
    are none (a GPU), they are computed here from each step counter."""
    scalars = slots.scalars
    torch._foreach_add_(slots.steps, 1)
    torch._foreach_lerp_(slots.exp_avgs, grads, 1.0 - slots.beta1)
    torch._foreach_mul_(slots.exp_avg_sqs, slots.beta2)
    torch._foreach_addcmul_(slots.exp_avg_sqs, grads, grads, value=1.0 - slots.beta2)
    for p, m, v, step in zip(slots.params, slots.exp_avgs, slots.exp_avg_sqs, slots.steps):
        if scalars is None:
            step_size = slots.lr / (1.0 - torch.pow(slots.beta1, step))
            bc2_sqrt = torch.sqrt(1.0 - torch.pow(slots.beta2, step))
        else:
            step_size, bc2_sqrt = scalars[0], scalars[1]
        p.sub_(step_size * m / (v.sqrt() / bc2_sqrt + slots.eps))
