"""grd_viz.fast.optim.adam_step is torch.optim.Adam's step: parameters and states bit-equal;
adam_in_graph (Adam written out for a compiled update) is it to float32 rounding."""

import copy
import math

import pytest
import torch

from grd_viz.fast.optim import adam_in_graph, adam_slots, adam_step, zero_grad


def _pair(**kw):
    torch.manual_seed(0)
    nets = [torch.nn.Sequential(torch.nn.Linear(5, 7), torch.nn.ReLU(), torch.nn.Linear(7, 2)) for _ in range(2)]
    copies = copy.deepcopy(nets)
    mk = lambda ns: [torch.optim.Adam(n.parameters(), lr=lr, **kw) for n, lr in zip(ns, (3e-4, 1e-3))]  # noqa: E731
    return nets, mk(nets), copies, mk(copies)


def _backward(nets, step):
    gen = torch.Generator().manual_seed(step)
    for i, n in enumerate(nets):
        if step % 3 == 2 and i == 1:
            continue  # a step in which the second optimizer's parameters have no gradient
        n(torch.randn(16, 5, generator=gen)).pow(2).mean().backward()


def _same(a_nets, a_opts, b_nets, b_opts):
    assert all(torch.equal(x, y) for na, nb in zip(a_nets, b_nets) for x, y in zip(na.parameters(), nb.parameters()))
    for oa, ob in zip(a_opts, b_opts):
        sa, sb = oa.state_dict(), ob.state_dict()
        assert sa["param_groups"] == sb["param_groups"] and sa["state"].keys() == sb["state"].keys()
        for k in sa["state"]:
            assert all(torch.equal(sa["state"][k][f], sb["state"][k][f]) for f in ("step", "exp_avg", "exp_avg_sq"))


def test_adam_step_is_the_fused_adam_step_bit_for_bit():
    nets, opts, copies, ref = _pair(fused=True)
    for step in range(6):
        zero_grad(*opts)
        for o in ref:
            o.zero_grad(set_to_none=True)
        _backward(nets, step), _backward(copies, step)
        adam_step(*opts)
        for o in ref:
            o.step()
        _same(nets, opts, copies, ref)
    assert all(p.grad is not None for p in nets[0].parameters())
    zero_grad(*opts)
    assert all(p.grad is None for n in nets for p in n.parameters())


def test_adam_step_continues_from_a_loaded_state():
    """A resumed run: states loaded into fresh optimizers, then stepped on."""
    nets, opts, copies, ref = _pair(fused=True)
    for step in range(3):
        _backward(nets, step), _backward(copies, step)
        for o in (*opts, *ref):
            o.step()
            o.zero_grad()
    fresh = [torch.optim.Adam(n.parameters(), lr=o.param_groups[0]["lr"], fused=True) for n, o in zip(nets, opts)]
    for f, o in zip(fresh, opts):
        f.load_state_dict(o.state_dict())
    _backward(nets, 3), _backward(copies, 3)
    adam_step(*fresh)
    for o in ref:
        o.step()
    _same(nets, fresh, copies, ref)


def test_an_optimizer_it_cannot_stand_in_for_takes_its_own_step():
    nets, opts, copies, ref = _pair(amsgrad=True)
    _backward(nets, 0), _backward(copies, 0)
    adam_step(*opts)
    for o in ref:
        o.step()
    _same(nets, opts, copies, ref)
    assert "max_exp_avg_sq" in opts[0].state[next(nets[0].parameters())]


def test_a_gradient_in_another_layout_than_its_parameter_is_read_by_index():
    """torch's fused kernel walks a gradient's memory in its parameter's layout: a transposed
    gradient view would be misread (torch.optim.Adam(fused=True).step() misreads it too)."""
    torch.manual_seed(0)
    p, q = torch.nn.Parameter(torch.randn(6, 4)), torch.nn.Parameter(torch.zeros(6, 4))
    with torch.no_grad():
        q.copy_(p)
    o_p, o_q = torch.optim.Adam([p], fused=True), torch.optim.Adam([q], fused=True)
    for _step in range(3):
        g = torch.randn(4, 6)
        p.grad, q.grad = g.t(), g.t().contiguous()  # the same values, two layouts
        adam_step(o_p)
        adam_step(o_q)
    assert torch.equal(p, q)


@pytest.mark.parametrize("scalars", ["handed in", "in the graph"])
def test_adam_in_graph_is_the_fused_step_to_float32_rounding(scalars):
    """On the optimizers' own state tensors (two optimizers, two learning rates): after many steps
    the parameters and moments are the fused step's to rounding, the step counters equal, and
    ``state_dict()`` is what Adam would save; with the slots' scalars (the CPU) and with the bias
    corrections computed from the step counters (a GPU's slots have no scalars)."""
    nets, opts, copies, ref = _pair(fused=True)
    for step in range(40):
        gen = torch.Generator().manual_seed(step)
        grads = [[torch.randn(p.shape, generator=gen) for p in n.parameters()] for n in nets]
        for n, gs in zip(copies, grads):
            for p, g in zip(n.parameters(), gs):
                p.grad = g.clone()
        adam_step(*ref)
        with torch.no_grad():
            for slots, gs in zip(adam_slots(*opts), grads):
                adam_in_graph(slots if scalars == "handed in" else slots._replace(scalars=None), gs)
    for na, nb in zip(nets, copies):
        for x, y in zip(na.parameters(), nb.parameters()):
            assert (x - y).abs().max() <= 1e-6 * y.abs().max()
    for oa, ob in zip(opts, ref):
        sa, sb = oa.state_dict(), ob.state_dict()
        assert sa["param_groups"] == sb["param_groups"] and sa["state"].keys() == sb["state"].keys()
        for k in sa["state"]:
            assert torch.equal(sa["state"][k]["step"], sb["state"][k]["step"])
            for f in ("exp_avg", "exp_avg_sq"):
                a, b = sa["state"][k][f], sb["state"][k][f]
                assert (a - b).abs().max() <= 1e-5 * b.abs().max()


def test_adam_slots_follow_a_loaded_state_and_refuse_what_they_cannot_stand_in_for():
    nets, opts, _, _ = _pair(fused=True)
    first = adam_slots(opts[0])
    assert first is adam_slots(opts[0]) or first == adam_slots(opts[0])
    opts[0].load_state_dict(copy.deepcopy(opts[0].state_dict()))
    again = adam_slots(opts[0])
    assert all(a is opts[0].state[p]["exp_avg"] for a, p in zip(again[0].exp_avgs, nets[0].parameters()))
    plain = torch.optim.Adam(nets[1].parameters(), lr=1e-3, amsgrad=True, fused=True)
    assert adam_slots(plain) is None


def _step_with_scalars_checked(nets, opts, step):
    """adam_slots' scalars checked against the textbook values for each group's coming step t
    (lr / (1 - beta1^t), sqrt(1 - beta2^t), in double precision, rounded to float32); then a
    step. Returns the slots."""
    slots = adam_slots(*opts)
    for s, o in zip(slots, opts):
        assert all(a is o.state[p]["exp_avg"] for a, p in zip(s.exp_avgs, o.param_groups[0]["params"]))
        t = float(s.steps[0]) + 1.0
        lr = o.param_groups[0]["lr"]
        want = torch.tensor([lr / (1.0 - 0.9 ** t), math.sqrt(1.0 - 0.999 ** t)], dtype=torch.float32)
        assert torch.equal(s.scalars, want), (step, t)
    zero_grad(*opts)
    _backward(nets, step)
    adam_step(*opts)
    return slots


def test_adam_slots_write_the_scalars_of_the_step_about_to_be_taken():
    """At each call, each group's scalars are those of the step t about to be taken, and they
    follow each group's own counter (the second optimizer skips a step now and then), in the
    same tensors."""
    nets, opts, _, _ = _pair(fused=True)
    first = adam_slots(*opts)
    for step in range(7):
        slots = _step_with_scalars_checked(nets, opts, step)
        assert all(s.scalars is kept.scalars for s, kept in zip(slots, first))
    assert float(first[0].steps[0]) == 7 and float(first[1].steps[0]) < 7


def test_a_copied_optimizer_writes_its_own_scalars():
    """A deep copy of optimizers whose slots were made (an agent copied mid-run) makes slots of its
    own (an optimizer's pickled state leaves them out): copied numpy views would write into
    arrays no longer shared with its tensors."""
    nets, opts, _, _ = _pair(fused=True)
    for step in range(3):
        _step_with_scalars_checked(nets, opts, step)
    nets_c, opts_c = copy.deepcopy((nets, opts))
    for step in range(3, 6):
        _step_with_scalars_checked(nets_c, opts_c, step)
