"""Deterministic episodes of a policy and how well r~ tracks the grounded reward: the one loop
that both the trainer's evaluations and the viewers' rollouts run."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class Step:
    """One step of a deterministic episode (what a viewer logs)."""

    t: int
    obs: np.ndarray
    action: np.ndarray
    next_obs: np.ndarray
    grounded: float               # the env's dense reward r_t
    frame: np.ndarray | None      # H x W x 3 uint8, when rendered this step
    done: bool


def steps(agent, env, seed: int, render_every: int = 0, max_steps: int = 0) -> Iterator[Step]:
    """A deterministic-policy episode, one :class:`Step` at a time; ``render_every`` K > 0 renders
    every K-th step (0: never); ``max_steps`` > 0 cuts the episode there."""
    frames = getattr(env, "grd_viz_frames", env.render)
    obs, _ = env.reset(seed=seed)
    t, done = 0, False
    while not done:
        frame = frames() if render_every and t % render_every == 0 else None
        act = agent.act(obs, deterministic=True)
        nxt, _, term, trunc, info = env.step(act)
        t += 1
        done = bool(term or trunc) or bool(max_steps and t >= max_steps)
        yield Step(t - 1, obs, act, nxt, float(info["dense_reward"]), frame, done)
        obs = nxt


#: How collected episodes choose their actions: ``policy`` acts on the state it meets (closed
#: loop); ``replayed`` plays, in order, the actions the policy took in another of its closed-loop
#: episodes, so no action reads the state it meets and the actions keep the policy's own
#: distribution. A policy that reads its state lets an input's own noise reach the actions and,
#: through them, the inputs the return depends on; the evidence's step-level model of one input
#: given the others then misses part of that dependence, and non-parents leak.
ACTIONS = ("replayed", "policy")
#: the seed offset of the closed-loop episodes whose actions a replayed collection plays
REPLAY_SEEDS = 1_000_003


def collect(agent, env, episodes: int, seed: int, capacity: int, actions: str = "policy"):
    """``episodes`` episodes (env seeds seed, seed+1, ...) in a fresh ReplayBuffer of ``capacity``
    rows, each closed with its return; ``actions`` (:data:`ACTIONS`) says how they act:
    ``policy``, the stochastic policy as training acts; ``replayed``, episode i plays the actions
    of closed-loop episode i+1 (of ``episodes`` run first on seeds ``seed + REPLAY_SEEDS``...),
    going on into the next one's where it outlasts them. The policy's noise is drawn from the seed
    too (the caller's torch RNG is left as it was): the same call gives the same episodes."""
    import torch

    from grd_viz.learn.buffer import ReplayBuffer

    if actions not in ACTIONS:
        raise ValueError(f"actions must be one of {', '.join(ACTIONS)}, got {actions!r}")
    if actions == "replayed":
        return replayed(collect(agent, env, episodes, seed + REPLAY_SEEDS, capacity), env, episodes, seed, capacity)
    buf = ReplayBuffer(capacity, env.observation_space.shape[0], env.action_space.shape[0])
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        _collect_into(buf, agent, env, episodes, seed)
    return buf


class _Replay:
    """Acts with a recorded action sequence, from a given row on, cycling at its end."""

    def __init__(self, actions: np.ndarray, start: int):
        self.actions, self.k = actions, start

    def act(self, obs):
        a = self.actions[self.k % len(self.actions)]
        self.k += 1
        return a


def replayed(source, env, episodes: int, seed: int, capacity: int):
    """``episodes`` episodes (env seeds seed, seed+1, ...) where episode i plays the actions of
    ``source``'s episode i+1 (mod its count) in order, and of the episodes after it where it runs
    longer: open loop, with the actions the policy took in other episodes."""
    from grd_viz.learn.buffer import ReplayBuffer

    starts = [start for start, _, _ in source.episodes.values()]  # in the order they were played
    if not starts:
        raise ValueError("replayed: the source buffer holds no episode to replay")
    acts = source.act[:source.size]
    buf = ReplayBuffer(capacity, env.observation_space.shape[0], env.action_space.shape[0])
    for i in range(episodes):
        _collect_into(buf, _Replay(acts, starts[(i + 1) % len(starts)]), env, 1, seed + i)
    return buf


def _collect_into(buf, agent, env, episodes: int, seed: int) -> None:
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        total, done = 0.0, False
        while not done:
            act = agent.act(obs)
            nxt, _, term, trunc, info = env.step(act)
            buf.add(obs, act, nxt, bool(term), float(info["dense_reward"]))
            total += float(info["dense_reward"])
            done, obs = bool(term or trunc), nxt
        buf.end_episode(total)


def pearson(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson's correlation; NaN where it is undefined (fewer than 2 points, a constant series)."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if len(x) < 2 or np.std(x) == 0 or np.std(y) == 0:
        return math.nan
    c = float(np.corrcoef(x, y)[0, 1])
    return c if math.isfinite(c) else math.nan


def rounded(x) -> list[float]:
    return [float(f"{v:.6g}") for v in np.asarray(x, np.float64).tolist()]


def evaluate(agent, env, episodes: int, seed: int) -> dict[str, Any]:
    """``episodes`` deterministic episodes (seeds seed, seed+1, ...): the return under the dense
    reward, and how well r~ tracks it per step (corr, MSE) over all of them."""
    returns, dense_all, pred_all = [], [], []
    curve: dict[str, list[float] | None] = {}
    for ep in range(episodes):
        rows = list(steps(agent, env, seed + ep))
        o, a, o2 = (np.array([getattr(s, k) for s in rows]) for k in ("obs", "action", "next_obs"))
        dense = np.array([s.grounded for s in rows])
        pred = agent.predicted_reward(o, a, o2)
        returns.append(float(np.sum(dense)))
        dense_all.append(dense), pred_all.append(pred)
        if ep == 0:  # Figure A1 of this evaluation: the first episode's two per-step rewards
            curve = {"grounded": rounded(dense), "redistributed": None if pred is None else rounded(pred)}
    out = {"eval_return": float(np.mean(returns)), "eval_return_std": float(np.std(returns)),
           "reward_corr": math.nan, "reward_mse": math.nan, "pred_return": math.nan, "curve": curve}
    if agent.has_reward_model:  # methods without a per-step model have no r~ to compare
        d, p = np.concatenate(dense_all), np.concatenate(pred_all)
        out.update(reward_corr=pearson(p, d), reward_mse=float(np.mean((p - d) ** 2)),
                   pred_return=float(np.sum(p) / max(episodes, 1)))
    return out
