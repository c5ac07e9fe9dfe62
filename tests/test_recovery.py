"""Structure recovery on the synthetic env, whose true masks are known exactly."""

import pytest

from grd_viz.config import TrainConfig
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.learn.trainer import train
from grd_viz.model.causal import structure_scores

from .conftest import SYN


@pytest.mark.parametrize("seed", [0, 1])
def test_short_run_recovers_the_true_masks(tmp_path, seed):
    cfg = TrainConfig(env=SYN, steps=5000, warmup_steps=1000, causal_lr=5e-3, hidden=64, seed=seed,
                      eval_every=5000, eval_episodes=2, checkpoint_every=5000, log_every=1000,
                      out=str(tmp_path / "run"), progress=False, threads=1)
    ckpt = load_checkpoint(train(cfg))
    learned = {k: v.numpy() for k, v in ckpt.masks["greedy"].items()}
    scores = structure_scores(learned, ckpt.env.true_masks)
    for name in ("s2r", "a2r", "s2s"):
        assert scores[name]["f1"] >= 0.9, (name, scores, ckpt.masks["probs"][name])
    # the learned reward tracks the grounded one on the evaluation episodes
    assert ckpt.history.reward_corr[-1] > 0.8
    # and the policy sees the compact state {x0, x1, x2, x3} (Eq. 7, K = 1), not x4 or x5
    compact = [l for l, m in zip(ckpt.obs_labels, ckpt.masks["compact"].tolist()) if m]
    assert set(compact) >= {"x1", "x3"} and not set(compact) & {"x4", "x5"}
