import numpy as np
import pytest

from grd_viz.learn.buffer import ReplayBuffer


def _fill(buf, lengths, start_value=0.0):
    v = start_value
    for L in lengths:
        for _ in range(L):
            buf.add(np.full(2, v), np.full(1, v), np.full(2, v + 1), False, v)
            v += 1
        buf.end_episode(float(L))
    return v


def test_the_target_variance_is_over_the_finished_episodes():
    buf = ReplayBuffer(100, 2, 1)
    assert buf.target_variance("mean") == 0.0
    _fill(buf, [3, 5, 4])  # returns 3, 5, 4 (each episode's length)
    buf.add(np.zeros(2), np.zeros(1), np.zeros(2), False, 0.0)  # an unfinished one is not counted
    assert buf.target_variance("sum") == pytest.approx(np.var([3.0, 5.0, 4.0]))
    assert buf.target_variance("mean") == pytest.approx(0.0)  # R/T = 1 for each
    tb = buf.sample_trajectories(2, np.random.default_rng(0), "sum")
    assert tb.target_var.item() == pytest.approx(np.var([3.0, 5.0, 4.0]))


def test_trajectories_are_whole_padded_episodes():
    buf = ReplayBuffer(100, 2, 1)
    _fill(buf, [3, 5])
    rng = np.random.default_rng(0)
    tb = buf.sample_trajectories(16, rng)
    assert tb.obs.shape == (16, 5, 2) and tb.valid.shape == (16, 5)
    for j in range(16):
        L = int(tb.valid[j].sum())
        assert L in (3, 5) and tb.returns[j].item() == float(L)
        first = tb.obs[j, 0, 0].item()
        assert tb.obs[j, :L, 0].tolist() == [first + i for i in range(L)]  # consecutive steps
        assert (tb.obs[j, L:] == 0).all()


def test_transitions_carry_bootstrap_flags_return_and_delayed_reward():
    buf = ReplayBuffer(10, 2, 1)
    buf.add(np.zeros(2), np.zeros(1), np.ones(2), True, 7.0)
    buf.end_episode(7.0)
    tb = buf.sample_transitions(4, np.random.default_rng(0))
    assert tb.done.tolist() == [1.0] * 4 and tb.episode_return.tolist() == [7.0] * 4
    assert tb.delayed.tolist() == [7.0] * 4  # the one step is the episode's last


def test_delayed_reward_is_the_return_at_the_last_step_only_and_complete_only_skips_running_episodes():
    buf = ReplayBuffer(100, 2, 1)
    _fill(buf, [3, 5])                                     # rows 0-2 (R 3), 3-7 (R 5)
    buf.add(np.full(2, 99.0), np.zeros(1), np.zeros(2), False, 0.0)  # row 8: a running episode
    rng = np.random.default_rng(0)
    tb = buf.sample_transitions(200, rng)
    v = tb.obs[:, 0].numpy()
    want = np.select([v == 2, v == 7], [3.0, 5.0], 0.0)   # last rows of the two episodes
    np.testing.assert_array_equal(tb.delayed.numpy(), want)
    assert np.isnan(tb.episode_return.numpy()[v == 99]).all() and (v == 99).any()
    assert tb.return_range == (3.0, 5.0)
    tc = buf.sample_transitions(200, rng, complete_only=True)
    assert (tc.obs[:, 0] != 99).all() and not np.isnan(tc.episode_return.numpy()).any()


def test_ring_wrap_drops_overwritten_episodes():
    buf = ReplayBuffer(10, 2, 1)
    _fill(buf, [4, 4, 4])  # the third episode overwrites rows 8, 9, 0, 1
    assert buf.size == 10 and buf.n_complete == 2
    assert sorted(l for _, l, _ in buf.episodes.values()) == [4, 4]
    tb = buf.sample_trajectories(20, np.random.default_rng(1))
    starts = set(tb.obs[:, 0, 0].tolist())
    assert starts == {4.0, 8.0}  # episode 0 is gone; episode 2 wraps and still reads in order
    assert set(tb.obs[tb.obs[:, 0, 0] == 8.0][0, :, 0].tolist()) == {8.0, 9.0, 10.0, 11.0}


def test_save_load_round_trip(tmp_path):
    buf = ReplayBuffer(50, 2, 1)
    _fill(buf, [3, 4])
    buf.add(np.full(2, 99.0), np.zeros(1), np.zeros(2), False, 0.0)  # an unfinished episode
    buf.save(tmp_path / "b.npz", step=8)
    other = ReplayBuffer(50, 2, 1)
    assert other.load(tmp_path / "b.npz") == 8
    assert other.size == 8 and other.episodes == buf.episodes
    assert np.array_equal(other.obs[:8], buf.obs[:8])
    assert other.n_episodes == buf.n_episodes + 1  # the unfinished one is closed, not continued
    assert not (tmp_path / "b.npz.tmp").exists()


def test_ircr_keeps_the_top_episodes_past_the_ring_and_draws_half_its_batch_from_them(tmp_path):
    """As RRD's code: the 10 highest-return episodes are copies the ring cannot overwrite; half of
    a batch comes from them; the return range spans the ring's episodes and the top ones."""
    rng = np.random.default_rng(0)
    b = ReplayBuffer(100, 2, 1, top_k=3)
    for ep, ret in enumerate([5.0, 1.0, 9.0, 2.0, 7.0, 3.0, 0.5, 0.2, 0.1, 0.3]):  # 10 episodes of 20 steps
        for _t in range(20):
            b.add(np.full(2, ep, np.float32), np.zeros(1, np.float32), np.full(2, ep, np.float32), False, 0.0)
        b.end_episode(ret)
    assert sorted(r for r, _ in b.top) == [5.0, 7.0, 9.0]  # episodes 0, 2, 4: long gone from the ring of 100 rows
    assert {int(e["obs"][0, 0]) for _, e in b.top} == {0, 2, 4}
    batch = b.sample_ircr(64, rng)
    assert batch.obs.shape == (64, 2)
    assert np.isin(batch.episode_return[32:].numpy(), np.float32([5, 7, 9])).all()  # the second half: the top ones
    assert np.isin(batch.episode_return[:32].numpy(), np.float32([3, 0.5, 0.2, 0.1, 0.3])).all()  # the ring's
    assert batch.return_range == pytest.approx((0.1, 9.0))
    assert all((batch.obs[32:, 0] == 0) | (batch.obs[32:, 0] == 2) | (batch.obs[32:, 0] == 4))
    b.save(tmp_path / "b.npz", 200)
    c = ReplayBuffer(100, 2, 1, top_k=3)
    assert c.load(tmp_path / "b.npz") == 200
    assert [(r, e["obs"].tolist()) for r, e in c.top] == [(r, e["obs"].tolist()) for r, e in b.top]  # resumed whole
