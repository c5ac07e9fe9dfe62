"""The fast paths of grd_viz.model.networks compute the plain functions: values and gradients."""

import pytest
import torch

from grd_viz.model import networks as N


@pytest.fixture
def plain():
    """Switch the fused oneDNN path off for the duration of a block."""
    class Switch:
        def __call__(self, fn):
            old, N.FUSED = N.FUSED, False
            try:
                return fn()
            finally:
                N.FUSED = old
    return Switch()


def _grads(fn, params, seed=1):
    out = fn()
    out = out if isinstance(out, tuple) else (out,)
    gen = torch.Generator().manual_seed(seed)
    loss = sum((o * torch.randn(o.shape, generator=gen)).sum() for o in out)
    return [o.detach() for o in out], torch.autograd.grad(loss, params)


def _close(a, b, rtol):
    for x, y in zip(a, b):
        scale = y.abs().max().clamp(min=1e-12)
        assert ((x - y).abs().max() / scale) <= rtol


def test_mdn_folded_first_layer_equals_the_concatenated_form():
    torch.manual_seed(0)
    m = N.MDNDynamics(7, 3, 64)
    obs, act = torch.randn(32, 7), torch.randn(32, 3)
    s2s = (torch.rand(7, 7) > 0.5).float().requires_grad_()
    a2s = (torch.rand(3, 7) > 0.5).float().requires_grad_()
    params = [s2s, a2s, *m.parameters()]
    out_fold, g_fold = _grads(lambda: m(obs, act, s2s, a2s), params)
    out_cat, g_cat = _grads(lambda: m.forward_concat(obs, act, s2s, a2s), params)
    _close(out_fold, out_cat, 1e-5)
    _close(g_fold, g_cat, 1e-3)   # ReLU boundaries move by rounding only
    assert all(g.abs().sum() > 0 for g in g_fold[:2])  # the masks get their gradient


@pytest.mark.skipif(not N.FUSED, reason="no oneDNN in this torch build")
@pytest.mark.parametrize("out", [1, 9])
def test_fused_mlp_equals_the_plain_layers(plain, out):
    torch.manual_seed(0)
    net = N.mlp(23, 64, out)
    x = torch.randn(4, 300, 23, requires_grad=True)  # >= FUSED_MIN_ROWS rows: the fused path
    params = [x, *net.parameters()]
    fused = _grads(lambda: net(x), params)
    ref = plain(lambda: _grads(lambda: torch.nn.Sequential.forward(net, x), params))
    _close(fused[0], ref[0], 1e-6)
    _close(fused[1], ref[1], 1e-5)
    assert fused[0][0].shape == (4, 300, out)


def test_small_batches_take_the_plain_path(monkeypatch):
    calls = []
    monkeypatch.setattr(N._LinearReLU, "apply",
                        lambda *a: calls.append(a) or torch.relu(torch.nn.functional.linear(*a)))
    net = N.mlp(5, 8, 3)
    net(torch.randn(N.FUSED_MIN_ROWS - 1, 5))
    assert not calls
    if N.FUSED:
        net(torch.randn(N.FUSED_MIN_ROWS, 5))
        assert len(calls) == 2


def test_mlp_keeps_the_sequential_parameter_names():
    """Checkpoints written before the fused forward load unchanged."""
    assert list(N.mlp(5, 8, 2).state_dict()) == ["0.weight", "0.bias", "2.weight", "2.bias", "4.weight", "4.bias"]


def test_fused_path_runs_without_grad():
    net = N.mlp(5, 8, 3)
    with torch.no_grad():
        y = net(torch.randn(10, 5))
    assert y.shape == (10, 3) and not y.requires_grad


def test_twin_critic_in_place_relus_give_the_out_of_place_values_and_gradients():
    torch.manual_seed(0)
    critic = N.TwinCritic(5, 2, 16)
    obs, act = torch.randn(32, 5), torch.randn(32, 2, requires_grad=True)

    def reference(obs, act):
        x = torch.cat([obs, act], dim=-1).expand(2, -1, -1)
        x = torch.nn.functional.relu(critic.l1(x))
        x = torch.nn.functional.relu(critic.l2(x))
        return critic.l3(x).squeeze(-1)

    grads = []
    for f in (critic, reference):
        critic.zero_grad(), act.grad.zero_() if act.grad is not None else None
        q = f(obs, act)
        (q * torch.arange(1.0, 3.0)[:, None]).sum().backward()
        grads.append((q.detach(), act.grad.clone(), [p.grad.clone() for p in critic.parameters()]))
    (q1, a1, p1), (q2, a2, p2) = grads
    assert torch.equal(q1, q2) and torch.equal(a1, a2)
    assert all(torch.equal(x, y) for x, y in zip(p1, p2))
