import numpy as np

from grd_viz.learn.buffer import ReplayBuffer


def _fill(buf, lengths, start_value=0.0):
    v = start_value
    for L in lengths:
        for _ in range(L):
            buf.add(np.full(2, v), np.full(1, v), np.full(2, v + 1), False, v)
            v += 1
        buf.end_episode(float(L))
    return v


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
