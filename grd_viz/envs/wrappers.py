"""The delayed-reward setting: reward 0 at every step, the episode's summed reward at its end."""

from __future__ import annotations

import gymnasium as gym


class EpisodicReturn(gym.Wrapper):
    """Turn a dense-reward env into an episodic-return one (the paper's setting).

    ``step`` returns reward 0 at every step and the sum of the episode's dense rewards at its last
    step (terminated or truncated). The dense ("grounded") reward travels in
    ``info["dense_reward"]`` for evaluation and drawing only; the learner never reads it.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._return = 0.0
        self._length = 0

    def reset(self, **kwargs):
        self._return = 0.0
        self._length = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, dense, terminated, truncated, info = self.env.step(action)
        dense = float(dense)
        self._return += dense
        self._length += 1
        info = dict(info)
        info["dense_reward"] = dense
        if terminated or truncated:
            info["episode_return"] = self._return
            info["episode_length"] = self._length
            return obs, self._return, terminated, truncated, info
        return obs, 0.0, terminated, truncated, info
