import math

import torch

from grd_viz.model import losses
from grd_viz.model.networks import MDNDynamics


def test_reward_loss_mean_and_sum_forms_with_padding():
    pred = torch.tensor([[1.0, 2.0, 3.0], [0.5, 0.5, 99.0]])  # second trajectory has 2 real steps
    valid = torch.tensor([[1.0, 1.0, 1.0], [1.0, 1.0, 0.0]])
    returns = torch.tensor([9.0, 2.0])
    # sum form: ((9 - 6)^2 + (2 - 1)^2) / 2 = 5
    loss, m = losses.reward_loss(pred, valid, returns, "sum")
    assert math.isclose(loss.item(), 5.0)
    # mean form: ((9-6)/3)^2 = 1, ((2-1)/2)^2 = 0.25 -> 0.625
    loss, m = losses.reward_loss(pred, valid, returns, "mean")
    assert math.isclose(loss.item(), 0.625)
    assert math.isclose(m["loss/rew"].item(), 0.625)


def test_dynamics_loss_is_mixture_nll():
    torch.manual_seed(0)
    logit_pi, mean, log_std = torch.randn(4, 3, 2), torch.randn(4, 3, 2), 0.3 * torch.randn(4, 3, 2)
    target = torch.randn(4, 3)
    loss, _ = losses.dynamics_loss(logit_pi, mean, log_std, target)
    # by hand: -log sum_k pi_k N(x; mu_k, sigma_k)
    pi = torch.softmax(logit_pi, -1)
    dens = torch.exp(-0.5 * ((target[...,
                                     None] - mean) / log_std.exp()) ** 2) / (log_std.exp() * math.sqrt(2 * math.pi))
    expected = -torch.log((pi * dens).sum(-1)).mean()
    assert torch.allclose(loss, expected, atol=1e-5)
    # a single-component mixture is a Gaussian
    lp = MDNDynamics.log_prob(torch.zeros(1, 1, 1), torch.zeros(1, 1, 1), torch.zeros(1, 1, 1), torch.zeros(1, 1))
    assert math.isclose(lp.item(), -0.5 * math.log(2 * math.pi), rel_tol=1e-6)


def _logits(ds=2, da=1, gap=0.0):
    l = lambda *s: torch.stack([torch.full(s, gap), torch.zeros(s)], -1)  # noqa: E731
    return {"s2r": l(ds), "a2r": l(da), "s2s": l(ds, ds), "a2s": l(da, ds)}


def test_sparsity_ce_and_l1_by_hand():
    logits = _logits(gap=0.0)  # every P = 0.5
    lam = (1.0, 10.0, 100.0, 1000.0, 10000.0)
    loss, m = losses.sparsity_loss(logits, lam, "l1")
    # s2r 2 edges, a2r 1, s2s 2 off-diag + 2 diag, a2s 2; each P = 0.5
    assert math.isclose(loss.item(), 0.5 * (2 * 1 + 1 * 10 + 2 * 100 + 2 * 1000 + 2 * 10000), rel_tol=1e-6)
    assert math.isclose(m["loss/sp_s2s_diag"].item(), 1.0)
    loss, m = losses.sparsity_loss(logits, lam, "ce")
    assert math.isclose(loss.item(), math.log(2) * (2 + 10 + 200 + 2000 + 20000), rel_tol=1e-6)
    # an off-diagonal edge moves the off-diagonal part only
    logits["s2s"][0, 1, 0] = 5.0
    _, m2 = losses.sparsity_loss(logits, lam, "l1")
    assert math.isclose(m2["loss/sp_s2s_diag"].item(), 1.0, rel_tol=1e-6)
    assert math.isclose(m2["loss/sp_s2s_offdiag"].item(), 0.5 + torch.sigmoid(torch.tensor(5.0)).item(), rel_tol=1e-6)



def test_sparsity_the_authors_form_mean_per_group_and_gated_by_hand():
    """The authors' L_sp: each group's mean (2 s->r edges, 1 a->r, 2 off-diagonal and 2 diagonal
    s->s, 2 a->s), its reward terms on only while L_rew <= 1e-4, its dynamics terms while L_dyn <= 0.5."""
    logits = _logits(gap=0.0)
    lam = (1.0, 10.0, 100.0, 1000.0, 10000.0)
    loss, _ = losses.sparsity_loss(logits, lam, "l1", reduce="mean")
    assert math.isclose(loss.item(), 0.5 * (1 + 10 + 100 + 1000 + 10000), rel_tol=1e-6)
    for l_rew, l_dyn, want in ((1e-5, 0.1, 1 + 10 + 100 + 1000 + 10000), (1e-3, 0.1, 100 + 1000 + 10000),
                               (1e-5, 0.9, 1 + 10), (1e-3, 0.9, 0)):
        gates = losses.sparsity_gates(torch.tensor(l_rew), torch.tensor(l_dyn), 1e-4, 0.5)
        loss, m = losses.sparsity_loss(logits, lam, "l1", reduce="mean", gates=gates)
        assert math.isclose(loss.item(), 0.5 * want, rel_tol=1e-6, abs_tol=1e-9), (l_rew, l_dyn)
        assert m["loss/sp_gate_rew"].item() == (l_rew <= 1e-4) and m["loss/sp_gate_dyn"].item() == (l_dyn <= 0.5)


def test_relative_weights_scale_the_reward_terms_only_by_hand():
    """Relative lambdas: the reward masks' terms times the target's variance, the dynamics' untouched."""
    logits = _logits(gap=0.0)
    lam = (1.0, 10.0, 100.0, 1000.0, 10000.0)
    loss, m = losses.sparsity_loss(logits, lam, "l1", reward_scale=torch.tensor(4.0))
    assert math.isclose(loss.item(), 0.5 * (4 * (2 * 1 + 10) + 2 * 100 + 2 * 1000 + 2 * 10000), rel_tol=1e-6)
    assert m["loss/sp_scale_rew"].item() == 4.0


def test_the_default_plan_is_the_authors_form_on_table_a2_tasks_and_relative_elsewhere():
    from grd_viz.config import (
        RELATIVE_SPARSITY,
        SPARSITY_TABLE_A2,
        Sparsity,
        TrainConfig,
    )

    assert TrainConfig(env="HalfCheetah-v5").sparsity_plan == Sparsity(SPARSITY_TABLE_A2["HalfCheetah"], "ce", "mean",
                                                                       True, False)
    for env in ("grd_viz/CausalChain-v0", "grd_viz/RandomMDP-v0", "mypkg:Thing-v1"):
        assert TrainConfig(env=env).sparsity_plan == Sparsity(RELATIVE_SPARSITY, "ce", "sum", False, True)
    # a flag given wins over the task's default
    plan = TrainConfig(env="Hopper-v5", sparsity_reduce="sum", sparsity_gate=False,
                       sparsity_scale="target").sparsity_plan
    assert (plan.reduce, plan.gate, plan.relative) == ("sum", False, True)
    assert not TrainConfig(env="grd_viz/RandomMDP-v0", sparsity_scale="none").sparsity_plan.relative
    # a format-1 checkpoint written before relative weights trains on as it was trained
    from grd_viz.store.checkpoint import migrate

    def version1(config):
        return TrainConfig.from_dict(migrate({"config": config}, 1)["config"])

    old = version1({"env": "grd_viz/CausalChain-v0", "sparsity_reduce": "sum", "sparsity_gate": False})
    assert old.sparsity_plan == Sparsity((1e-2, 3e-3, 3e-3, 1e-3, 3e-3), "ce", "sum", False, False)
    old = version1({"env": "grd_viz/RandomMDP-v0", "sparsity_reduce": "sum", "sparsity_gate": False})
    assert old.sparsity_plan.lambdas == SPARSITY_TABLE_A2["HalfCheetah"] and not old.sparsity_plan.relative
    # and one written with it keeps what it says
    again = TrainConfig.from_dict(TrainConfig(env="grd_viz/RandomMDP-v0").to_dict())
    assert again.sparsity_plan == TrainConfig(env="grd_viz/RandomMDP-v0").sparsity_plan


def test_sac_losses_by_hand():
    q = torch.tensor([[1.0, 2.0], [3.0, 0.0]])  # (2 critics, B = 2)
    reward, done = torch.tensor([1.0, 1.0]), torch.tensor([0.0, 1.0])
    next_q = torch.tensor([[2.0, 5.0], [4.0, 6.0]])
    next_logp, alpha = torch.tensor([0.5, 0.5]), torch.tensor(2.0)
    loss, _ = losses.critic_loss(q, reward, done, next_q, next_logp, alpha, gamma=0.5)
    # targets: 1 + 0.5 * (min(2,4) - 1) = 1.5 ; 1 (done)
    t = torch.tensor([1.5, 1.0])
    expected = ((q[0] - t) ** 2).mean() + ((q[1] - t) ** 2).mean()
    assert torch.isclose(loss, expected)
    loss, _ = losses.actor_loss(torch.tensor([[1.0, 4.0], [2.0, 3.0]]), torch.tensor([0.1, -0.1]), alpha)
    assert math.isclose(loss.item(), ((0.2 - 1.0) + (-0.2 - 3.0)) / 2, rel_tol=1e-6)
    log_alpha = torch.tensor(0.0, requires_grad=True)
    loss, _ = losses.alpha_loss(log_alpha, torch.tensor([1.0, 3.0]), target_entropy=-1.0)
    assert math.isclose(loss.item(), -0.0 * 1.0)
    loss.backward()
    assert math.isclose(log_alpha.grad.item(), -((1 - 1) + (3 - 1)) / 2)
