"""The trajectory replay buffer: preallocated step arrays plus a table of complete episodes.

Steps are stored in a ring of ``capacity`` rows (obs, action, next obs, terminated, dense reward).
Each finished episode is recorded as (start row, length, return R). L_rew samples M whole
episodes; L_dyn and SAC sample N transitions. When the ring wraps, the episodes whose rows are
overwritten leave the table. The dense reward is stored for evaluation and drawing, and for the
``sac-dense`` oracle only: :class:`TransitionBatch` carries it, and no other method reads it.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field

import numpy as np
import torch

from grd_viz.store.atomic import open_atomic


@dataclass
class TransitionBatch:
    obs: torch.Tensor
    act: torch.Tensor
    next_obs: torch.Tensor
    done: torch.Tensor          # terminated (not truncated): no bootstrap
    episode_return: torch.Tensor  # R of the transition's episode (NaN while it is unfinished)
    delayed: torch.Tensor  # the delayed reward as the env gave it: R at an episode's last step, else 0
    dense: torch.Tensor    # the dense reward: read by the sac-dense oracle only
    return_range: tuple[float, float] = (0.0, 0.0)  # min and max R over the buffer's episodes

    def to(self, device: torch.device) -> TransitionBatch:
        return _moved(self, device)


@dataclass
class TrajectoryBatch:
    obs: torch.Tensor     # (M, T, d_s), zero-padded
    act: torch.Tensor     # (M, T, d_a)
    next_obs: torch.Tensor
    valid: torch.Tensor   # (M, T) 1 where a real step
    returns: torch.Tensor  # (M,)
    # () Var of L_rew's target over the buffer's finished episodes: R/T ('mean' form) or R ('sum'),
    # what relative sparsity weights multiply (ReplayBuffer.target_variance)
    target_var: torch.Tensor = field(default_factory=lambda: torch.tensor(1.0))

    def to(self, device: torch.device) -> TrajectoryBatch:
        return _moved(self, device)


def _moved(batch, device: torch.device):
    """A batch with its tensors on ``device`` (the buffer samples in host memory)."""
    return dataclasses.replace(batch, **{f.name: getattr(batch, f.name).to(device) for f in dataclasses.fields(batch)
                                         if torch.is_tensor(getattr(batch, f.name))})


class ReplayBuffer:
    def __init__(self, capacity: int, obs_dim: int, act_dim: int, top_k: int = 0):
        self.capacity, self.obs_dim, self.act_dim = int(capacity), obs_dim, act_dim
        # IRCR (as RRD's code has it): copies of the top_k highest-return episodes ever seen, kept
        # after the ring overwrites them: (return, {"obs", "act", "next_obs", "done"})
        self.top_k = int(top_k)
        self.top: list[tuple[float, dict[str, np.ndarray]]] = []
        # np.zeros maps lazily: untouched capacity costs no memory.
        self.obs = np.zeros((self.capacity, obs_dim), np.float32)
        self.act = np.zeros((self.capacity, act_dim), np.float32)
        self.next_obs = np.zeros((self.capacity, obs_dim), np.float32)
        self.done = np.zeros(self.capacity, np.float32)
        self.dense = np.zeros(self.capacity, np.float32)
        self.ep_id = np.full(self.capacity, -1, np.int64)  # episode index of each row
        # per row, filled when its episode ends: the episode's return (NaN before) and "last step"
        self.row_return = np.full(self.capacity, np.nan, np.float32)
        self.row_last = np.zeros(self.capacity, bool)
        self.ptr = 0          # next row to write
        self.size = 0         # rows filled
        self.n_episodes = 0   # episodes begun so far (index of the current one)
        self._cur_start = 0
        self._cur_len = 0
        # complete episodes: index -> (start, length, return)
        self.episodes: dict[int, tuple[int, int, float]] = {}

    @staticmethod
    def bytes_for(capacity: int, obs_dim: int, act_dim: int) -> int:
        """Memory of a full buffer of ``capacity`` rows (the arrays of ``__init__``)."""
        return int(capacity) * (4 * (2 * obs_dim + act_dim) + 4 + 4 + 8 + 4 + 1)

    # ---------------------------------------------------------------- writing
    def add(self, obs, act, next_obs, terminated: bool, dense: float) -> None:
        i = self.ptr
        old = int(self.ep_id[i])
        if old >= 0:
            self.episodes.pop(old, None)  # its first row is being overwritten
        self.obs[i], self.act[i], self.next_obs[i] = obs, act, next_obs
        self.done[i], self.dense[i], self.ep_id[i] = float(terminated), dense, self.n_episodes
        self.row_return[i], self.row_last[i] = np.nan, False
        if self._cur_len == 0:
            self._cur_start = i
        self._cur_len += 1
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def end_episode(self, episode_return: float) -> None:
        """Close the current episode with its observed return R."""
        if self._cur_len and self._cur_len <= self.capacity:
            self.episodes[self.n_episodes] = (self._cur_start, self._cur_len, float(episode_return))
            self._mark(self._cur_start, self._cur_len, episode_return)
            if self.top_k:
                self._keep_top(self._cur_start, self._cur_len, float(episode_return))
        self.abandon_episode()

    def _keep_top(self, start: int, length: int, episode_return: float) -> None:
        if len(self.top) >= self.top_k:
            worst = min(range(len(self.top)), key=lambda i: self.top[i][0])
            if self.top[worst][0] > episode_return:
                return
            self.top.pop(worst)
        rows = (start + np.arange(length)) % self.capacity
        self.top.append((episode_return, {"obs": self.obs[rows].copy(), "act": self.act[rows].copy(),
                                          "next_obs": self.next_obs[rows].copy(), "done": self.done[rows].copy()}))

    def _mark(self, start: int, length: int, episode_return: float) -> None:
        rows = (start + np.arange(length)) % self.capacity
        self.row_return[rows] = episode_return
        self.row_last[rows[-1]] = True

    def abandon_episode(self) -> None:
        """Start a new episode without recording the current one (its steps stay as transitions)."""
        self.n_episodes += 1
        self._cur_len = 0

    # ---------------------------------------------------------------- sampling
    def sample_transitions(self, n: int, rng: np.random.Generator, complete_only: bool = False) -> TransitionBatch:
        """N transitions uniformly from the filled rows; ``complete_only``: only rows of finished
        episodes (IRCR needs each transition's return), redrawing the others."""
        idx = rng.integers(0, self.size, size=n)
        if complete_only:
            if not self.episodes:
                raise ValueError("no complete episode in the buffer yet")
            for _ in range(1000):
                bad = np.flatnonzero(np.isnan(self.row_return[idx]))
                if not len(bad):
                    break
                idx[bad] = rng.integers(0, self.size, size=len(bad))
        take, t = np.take, torch.from_numpy  # np.take: a row gather without fancy indexing's general path
        ret = take(self.row_return, idx)
        delayed = np.where(take(self.row_last, idx), ret, np.float32(0))
        return TransitionBatch(t(take(self.obs, idx, 0)), t(take(self.act, idx, 0)), t(take(self.next_obs, idx, 0)),
                               t(take(self.done, idx)), t(ret), t(delayed), t(take(self.dense, idx)),
                               self.return_range())

    def sample_ircr(self, n: int, rng: np.random.Generator) -> TransitionBatch:
        """IRCR's batch as RRD's code draws it: half uniformly from the finished episodes' rows,
        half uniformly over the steps of the top episodes; the return range over both."""
        half = self.sample_transitions(n // 2, rng, complete_only=True)
        lengths = np.array([len(ep["done"]) for _, ep in self.top])
        steps = rng.integers(0, lengths.sum(), size=n - n // 2)
        which = np.searchsorted(np.cumsum(lengths), steps, side="right")
        offset = steps - np.concatenate([[0], np.cumsum(lengths)[:-1]])[which]
        pick = lambda k: np.stack([self.top[w][1][k][o] for w, o in zip(which, offset)])  # noqa: E731
        ret = np.array([self.top[w][0] for w in which], np.float32)
        last = offset == lengths[which] - 1
        t = torch.from_numpy
        fifo = self.episode_returns()
        tops = np.array([r for r, _ in self.top], np.float32)
        every = np.concatenate([fifo, tops])
        rr = (float(every.min()), float(every.max()))
        cat = lambda a, b: torch.cat([a, t(np.ascontiguousarray(b))])  # noqa: E731
        return TransitionBatch(cat(half.obs, pick("obs")), cat(half.act, pick("act")),
                               cat(half.next_obs, pick("next_obs")), cat(half.done, pick("done")),
                               cat(half.episode_return, ret), cat(half.delayed,
                                                                  np.where(last, ret, 0.0).astype(np.float32)),
                               torch.cat([half.dense, torch.full((n - n // 2,), float("nan"))]), rr)

    def sample_trajectories(self, m: int, rng: np.random.Generator, form: str = "mean") -> TrajectoryBatch:
        """M whole finished episodes, uniformly, zero-padded to the longest; ``form`` (L_rew's) picks
        the batch's ``target_var``."""
        keys = list(self.episodes)
        chosen = [self.episodes[keys[int(k)]] for k in rng.integers(0, len(keys), size=m)]
        t_max = max(length for _, length, _ in chosen)
        valid = np.zeros((m, t_max), np.float32)
        for j, (_, length, _) in enumerate(chosen):
            valid[j, :length] = 1.0

        def gather(arr: np.ndarray) -> torch.Tensor:  # zero-padded; a slice copy unless it wraps around
            out = np.zeros((m, t_max, arr.shape[1]), np.float32)
            for j, (start, length, _) in enumerate(chosen):
                if start + length <= self.capacity:
                    out[j, :length] = arr[start:start + length]
                else:
                    out[j, :length] = arr[(start + np.arange(length)) % self.capacity]
            return torch.from_numpy(out)

        return TrajectoryBatch(gather(self.obs), gather(self.act), gather(self.next_obs), torch.from_numpy(valid),
                               torch.tensor([r for _, _, r in chosen], dtype=torch.float32),
                               torch.tensor(self.target_variance(form), dtype=torch.float32))

    @property
    def n_complete(self) -> int:
        return len(self.episodes)

    def return_range(self) -> tuple[float, float]:
        """Min and max R over the buffer's complete episodes (cached until the table changes)."""
        key = (self.n_episodes, len(self.episodes))
        if getattr(self, "_rr_key", None) != key:
            r = self.episode_returns()
            self._rr = (float(r.min()), float(r.max())) if len(r) else (0.0, 0.0)
            self._rr_key = key
        return self._rr

    def target_variance(self, form: str = "mean") -> float:
        """Var over the buffer's finished episodes of L_rew's target: R/T (``form='mean'``) or R
        (``'sum'``); 0 with fewer than two episodes (cached until the table changes)."""
        key = (self.n_episodes, len(self.episodes), form)
        if getattr(self, "_tv_key", None) != key:
            ep = np.array([(r, length) for _, length, r in self.episodes.values()], np.float64).reshape(-1, 2)
            y = ep[:, 0] / ep[:, 1] if form == "mean" else ep[:, 0]
            self._tv = float(y.var()) if len(y) > 1 else 0.0
            self._tv_key = key
        return self._tv

    def episode_returns(self) -> np.ndarray:
        return np.array([r for _, _, r in self.episodes.values()], np.float32)

    # ---------------------------------------------------------------- persistence
    def saved_bytes(self) -> int:
        """About the size of the file :meth:`save` writes now."""
        row = 4 * (2 * self.obs_dim + self.act_dim) + 4 + 4 + 8
        top = sum(len(e["done"]) for _, e in self.top) * (4 * (2 * self.obs_dim + self.act_dim) + 4)
        return self.size * row + top + 32 * len(self.episodes) + 4096

    def save(self, path: str | os.PathLike, step: int) -> None:
        """Write the filled rows atomically (npz, no pickles) tagged with the trainer's step."""
        n = self.size
        ep = np.array([(k, s, l, r) for k, (s, l, r) in self.episodes.items()], np.float64).reshape(-1, 4)
        with open_atomic(path) as f:
            top = {f"top_{k}": np.concatenate([e[k] for _, e in self.top]) if self.top else np.zeros(0, np.float32)
                   for k in ("obs", "act", "next_obs", "done")}
            np.savez(f, obs=self.obs[:n], act=self.act[:n], next_obs=self.next_obs[:n], done=self.done[:n],
                     dense=self.dense[:n], ep_id=self.ep_id[:n], episodes=ep, **top,
                     top_returns=np.array([r for r, _ in self.top], np.float64),
                     top_lengths=np.array([len(e["done"]) for _, e in self.top], np.int64),
                     meta=np.array([self.capacity, self.ptr, self.size, self.n_episodes, step, self._cur_len],
                                   np.int64))

    def load(self, path: str | os.PathLike) -> int:
        """Read what ``save`` wrote; returns the step it was saved at."""
        with np.load(path, allow_pickle=False) as z:
            capacity, ptr, size, n_episodes, step, cur_len = (int(x) for x in z["meta"])
            unwrapped = ptr == size and size <= self.capacity  # rows 0..size-1 in order
            shapes = z["obs"].shape[1:] != (self.obs_dim,) or z["act"].shape[1:] != (self.act_dim,)
            if (capacity != self.capacity and not unwrapped) or shapes:
                raise ValueError("buffer shape differs from the run's config")
            for name in ("obs", "act", "next_obs", "done", "dense", "ep_id"):
                getattr(self, name)[:size] = z[name]
            self.ptr, self.size, self.n_episodes = ptr, size, n_episodes
            self.episodes = {int(k): (int(s), int(l), float(r)) for k, s, l, r in z["episodes"]}
            self.top = []
            if "top_lengths" in z.files and len(z["top_lengths"]):
                bounds = np.concatenate([[0], np.cumsum(z["top_lengths"])])
                for r, a, b in zip(z["top_returns"], bounds[:-1], bounds[1:]):
                    self.top.append((float(r),
                                     {k: z[f"top_{k}"][a:b].copy() for k in ("obs", "act", "next_obs", "done")}))
        self.row_return[:] = np.nan
        self.row_last[:] = False
        for s, l, r in self.episodes.values():
            self._mark(s, l, r)
        # An episode that was running at save time is not resumed: its steps stay as transitions.
        self.n_episodes += 1 if cur_len else 0
        self._cur_len = 0
        return step
