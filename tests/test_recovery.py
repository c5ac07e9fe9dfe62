"""Structure recovery on the synthetic env, whose true masks are known exactly."""

import pytest

from grd_viz.learn.runstate import load_checkpoint
from grd_viz.learn.trainer import train
from grd_viz.model.causal import structure_scores

from .conftest import chain_config


@pytest.fixture(params=[0, pytest.param(1, marks=pytest.mark.slow)], ids=["seed0", "seed1"])
def chain(request, tmp_path):
    """The shared run of seed 0, or (slow: bench/slow_tests.py) a run of seed 1 with the same config."""
    if request.param == 0:
        return request.getfixturevalue("chain_run")
    return train(chain_config(tmp_path, seed=request.param))


def test_short_run_recovers_the_true_masks(chain):
    ckpt = load_checkpoint(chain)
    learned = {k: v.numpy() for k, v in ckpt.masks["greedy"].items()}
    scores = structure_scores(learned, ckpt.env.true_masks)
    for name in ("s2r", "a2r", "s2s"):
        assert scores[name]["f1"] >= 0.9, (name, scores, ckpt.masks["probs"][name])
    # the learned reward tracks the grounded one on the evaluation episodes
    assert ckpt.history.reward_corr[-1] > 0.8
    # and the policy sees the compact state {x0, x1, x2, x3} (Eq. 7, K = 1), not x4 or x5
    compact = [l for l, m in zip(ckpt.obs_labels, ckpt.masks["compact"].tolist()) if m]
    assert set(compact) >= {"x1", "x3"} and not set(compact) & {"x4", "x5"}
