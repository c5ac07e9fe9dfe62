"""The baselines of appendix C.1 behind the redistribution interface: RRD (biased and unbiased),
IRCR, SAC on the delayed reward and SAC on the dense reward."""

import math

import numpy as np
import pytest
import torch

from grd_viz.config import METHODS, TrainConfig
from grd_viz.learn.buffer import ReplayBuffer, TrajectoryBatch
from grd_viz.learn.redistribution import CLASSES, make_redistributor
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.learn.trainer import train
from grd_viz.model.losses import randomized_return_loss

from .conftest import tiny_config

BASELINES = [m for m in METHODS if m != "grd"]


def test_every_cli_method_has_a_redistributor_built_from_the_same_arguments():
    assert list(CLASSES) == list(METHODS)
    cfg = TrainConfig(env="x", hidden=8)
    for m in METHODS:
        red = make_redistributor(m, 3, 2, cfg)
        assert red.name == m and red.cfg is cfg


@pytest.mark.parametrize("method", BASELINES)
def test_each_method_trains_and_writes_a_loadable_checkpoint(tmp_path, method):
    path = train(tiny_config(tmp_path, method=method, steps=300, eval_every=300, checkpoint_every=300))
    ckpt = load_checkpoint(path)
    assert ckpt.method == method and ckpt.step == 300 and ckpt.masks is None
    assert ckpt.reward_parents() == ([], [])
    agent = ckpt.agent()
    obs, act = np.zeros((5, ckpt.env.obs_dim)), np.zeros((5, ckpt.env.act_dim))
    r = agent.predicted_reward(obs, act, obs)
    assert (r is not None) == method.startswith("rrd")
    assert len(ckpt.history.step) == 1
    corr = ckpt.history.reward_corr[0].item()
    assert math.isfinite(corr) == method.startswith("rrd")


def test_rrd_loss_matches_a_hand_computation_with_and_without_the_correction():
    pred = torch.tensor([[1.0, 2.0, 4.0], [0.5, 0.5, 0.0]])
    picked = torch.tensor([[1.0, 1.0, 1.0], [1.0, 1.0, 0.0]])  # episode 2 has T = 2 < K = 3
    returns = torch.tensor([30.0, 3.0])
    lengths = torch.tensor([10.0, 2.0])
    # episode 1: mean 7/3, (3 - 7/3)^2 = 4/9; var (ddof 1) = ((1-7/3)^2+(2-7/3)^2+(4-7/3)^2)/2 = 7/3
    #            correction 7/3 * (1 - 3/10) / 3 = 49/90
    # episode 2: mean 0.5, (1.5 - 0.5)^2 = 1; var 0, correction 0 (K = T)
    biased, _ = randomized_return_loss(pred, picked, returns, lengths, unbiased=False)
    unbiased, m = randomized_return_loss(pred, picked, returns, lengths, unbiased=True)
    assert biased.item() == pytest.approx((4 / 9 + 1) / 2)
    assert unbiased.item() == pytest.approx((4 / 9 - 49 / 90 + 1) / 2)
    assert m["loss/rrd_var"].item() == pytest.approx(49 / 90 / 2)


def test_rrd_samples_k_distinct_real_steps_of_each_episode():
    cfg = TrainConfig(env="x", rrd_samples=4, hidden=8)
    rrd = make_redistributor("rrd", 1, 1, cfg)
    seen = []
    rrd._r = lambda o, a, o2: seen.append(o[..., 0].clone()) or o[..., 0] * 0 + rrd.net[0].bias.sum()
    obs = torch.arange(1, 21, dtype=torch.float32).reshape(2, 10, 1)
    valid = torch.ones(2, 10)
    valid[1, 3:] = 0  # a 3-step episode: all three steps, padding never picked
    obs = obs * valid[..., None]
    traj = TrajectoryBatch(obs, torch.zeros(2, 10, 1), obs, valid, torch.tensor([1.0, 1.0]))
    rrd.update(traj, None)
    first, second = seen[0][0].tolist(), seen[0][1].tolist()
    assert len(set(first)) == 4 and all(1 <= x <= 10 for x in first)
    assert sorted(x for x in second if x) == [11.0, 12.0, 13.0]


def test_ircr_reward_is_the_min_max_normalised_return_over_the_buffer():
    buf = ReplayBuffer(100, 2, 1)
    for length, ret in ((3, -2.0), (4, 6.0), (2, 2.0)):
        for _ in range(length):
            buf.add(np.full(2, ret), np.zeros(1), np.zeros(2), False, 1.0)
        buf.end_episode(ret)
    buf.add(np.full(2, 50.0), np.zeros(1), np.zeros(2), False, 1.0)  # a running episode
    ircr = make_redistributor("ircr", 2, 1, TrainConfig(env="x"))
    assert ircr.complete_transitions and not ircr.has_reward_model
    tb = buf.sample_transitions(64, np.random.default_rng(1), complete_only=True)
    r = ircr.train_reward(tb).numpy()
    ret = tb.obs[:, 0].numpy()
    np.testing.assert_allclose(r, (ret - -2.0) / (6.0 - -2.0))
    assert set(np.round(r, 6)) == {0.0, 0.5, 1.0}


def test_only_the_oracle_reads_the_dense_reward():
    buf = ReplayBuffer(100, 2, 1)
    for _ in range(2):
        for t in range(5):
            buf.add(np.random.rand(2), np.random.rand(1), np.random.rand(2), False, float(t))
        buf.end_episode(10.0)
    tb = buf.sample_transitions(32, np.random.default_rng(0))
    cfg = TrainConfig(env="x", hidden=8)
    dense = make_redistributor("sac-dense", 2, 1, cfg).train_reward(tb)
    assert torch.equal(dense, tb.dense)
    delayed = make_redistributor("sac-delayed", 2, 1, cfg).train_reward(tb)
    assert torch.equal(delayed, tb.delayed) and set(delayed.tolist()) <= {0.0, 10.0}
    tb.dense = torch.full_like(tb.dense, float("nan"))
    for m in METHODS:
        if m != "sac-dense":
            r = make_redistributor(m, 2, 1, cfg).train_reward(tb)
            assert torch.isfinite(r).all(), m
