import torch

from grd_viz.model.causal import (
    CausalStructure,
    compact_state,
    edge_probs,
    f1_score,
    greedy_mask,
    straight_through_gumbel,
    structure_scores,
)


def test_straight_through_forward_is_hard_and_gradient_is_soft():
    logits = torch.tensor([[0.3, -0.2], [1.0, 2.0], [-1.0, 0.5]], requires_grad=True)
    noise = torch.tensor([0.1, -2.0, 0.9])  # a fixed Logistic(0, 1) draw = g_exists - g_absent
    hard = straight_through_gumbel(logits, tau=0.7, noise=noise)
    assert hard.tolist() == [1.0, 0.0, 0.0]  # argmax of the perturbed logits
    w = torch.tensor([1.0, -2.0, 0.5])
    (hard * w).sum().backward()
    g_st = logits.grad.clone()
    # the gradient is that of the soft two-class Gumbel-Softmax sample with the same noise
    logits.grad = None
    gumbels = torch.stack([noise, torch.zeros(3)], -1)
    soft = torch.softmax((logits + gumbels) / 0.7, dim=-1)[..., 0]
    (soft * w).sum().backward()
    assert torch.allclose(g_st, logits.grad, atol=1e-6)


def test_straight_through_batched_samples_match_the_composite_form():
    # independent per-step samples of the same edges (GRD's per-step reward masks): the values
    # and the logits' gradient (summed over the samples) are those of hard + (soft - soft.detach())
    # on the expanded logits with the same noise
    torch.manual_seed(1)
    logits = torch.randn(5, 2, requires_grad=True)
    noise = torch.logit(torch.rand(3, 4, 5))
    w = torch.randn(3, 4, 5)
    hard = straight_through_gumbel(logits, tau=0.5, noise=noise)
    (hard * w).sum().backward()
    g = logits.grad.clone()
    logits.grad = None
    soft = torch.sigmoid((logits.expand(3, 4, 5, 2)[..., 0] - logits.expand(3, 4, 5, 2)[..., 1] + noise) / 0.5)
    ref = (soft > 0.5).float() + (soft - soft.detach())
    (ref * w).sum().backward()
    assert torch.equal(hard, ref.detach())
    assert torch.allclose(g, logits.grad, rtol=1e-5, atol=1e-6)
    # drawn noise has the batch's leading shape
    assert straight_through_gumbel(logits, tau=0.5, batch=(3, 4)).shape == (3, 4, 5)


def test_straight_through_samples_bernoulli_of_the_edge_probability():
    torch.manual_seed(0)
    logits = torch.tensor([[1.0, 0.0], [-2.0, 0.0]]).expand(20000, 2, 2)
    freq = straight_through_gumbel(logits, tau=1.0).mean(0)
    assert torch.allclose(freq, torch.sigmoid(torch.tensor([1.0, -2.0])), atol=0.015)


def test_greedy_and_probs():
    logits = torch.tensor([[1.0, 1.0], [0.0, 2.0], [3.0, -1.0]])
    assert greedy_mask(logits).tolist() == [1.0, 0.0, 1.0]  # a tie keeps the edge (Eq. A14: >=)
    assert torch.allclose(edge_probs(logits), torch.tensor([0.5, torch.sigmoid(torch.tensor(-2.0)).item(),
                                                            torch.sigmoid(torch.tensor(4.0)).item()]))
    cs = CausalStructure(3, 2, init_gap=1.0)
    assert {k: tuple(v.shape) for k, v in cs.logits().items()} == {
        "s2r": (3, 2), "a2r": (2, 2), "s2s": (3, 3, 2), "a2s": (2, 3, 2)}
    assert all(torch.allclose(p, torch.sigmoid(torch.tensor(1.0))) for p in cs.probs().values())
    assert all(bool((g == 1).all()) for g in cs.greedy().values())


def test_compact_state_per_dimension():
    # reward parent: dim 2. s->s[source, target]: 0 -> 2, 1 -> 0, 3 -> 3 (self loop, irrelevant)
    s2r = torch.tensor([0.0, 0.0, 1.0, 0.0])
    s2s = torch.zeros(4, 4)
    s2s[0, 2] = s2s[1, 0] = s2s[3, 3] = 1.0
    assert compact_state(s2r, s2s, horizon=1).tolist() == [1.0, 0.0, 1.0, 0.0]
    assert compact_state(s2r, s2s, horizon=2).tolist() == [1.0, 1.0, 1.0, 0.0]
    # not collapsed to a scalar (the authors' code's reduce over the wrong axis)
    assert compact_state(torch.zeros(4), s2s).tolist() == [0.0, 0.0, 0.0, 0.0]
    # orientation: an edge target -> source must not count
    s2s_t = torch.zeros(4, 4)
    s2s_t[2, 0] = 1.0
    assert compact_state(s2r, s2s_t).tolist() == [0.0, 0.0, 1.0, 0.0]


def test_structure_scores():
    assert f1_score([1, 0, 1], [1, 0, 1]) == 1.0
    assert f1_score([1, 1, 0], [1, 0, 1]) == 0.5
    assert f1_score([0, 0], [0, 0]) == 1.0
    s = structure_scores({"s2r": [1, 1, 0]}, {"s2r": [1, 0, 0], "a2r": [1]})
    assert s == {"s2r": {"precision": 0.5, "recall": 1.0, "f1": 2 / 3, "shd": 1}}  # masks known in both only
    assert structure_scores({"s2r": [0, 0]}, {"s2r": [0, 1]})["s2r"] == {"precision": 1.0, "recall": 0.0, "f1": 0.0,
                                                                         "shd": 1}
