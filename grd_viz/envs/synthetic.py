"""A small env whose causal structure is known exactly, so structure recovery can be tested.

``grd_viz/CausalChain-v0``: 6 state dims, 3 action dims, 50-step episodes, linear-Gaussian
dynamics and a mildly nonlinear reward of two state dims and one action dim::

    x0' = 0.8 x0 + 0.5 u0            x3' = 0.8 x3 + 0.6 x2
    x1' = 0.8 x1 + 0.6 x0            x4' = 0.7 x4 + 0.5 u2      (never reaches the reward)
    x2' = 0.7 x2 + 0.5 u1            x5' = 0.9 x5               (pure noise)
    r   = x1 + tanh(2 x3) - 2 (u0 - 0.5)^2

each x' with Gaussian noise of std 0.1, except the reward parents x1 and x3 (std 0.2: they vary
on their own too, so they are not mere echoes of their parents x0 and x2). True reward parents: x1, x3 and u0; the compact policy state
(K = 1) is {x0, x1, x2, x3}; x4, x5, u1 (only through x2), u2 are irrelevant to the reward
within one step. Wrap it with the episodic wrapper (grd_viz.envs.make_env does) for the delayed
setting. ``true_masks()`` returns the four masks in GRD's orientation ([source, target]).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

# A[target, source] and B[target, action]
_A = np.array([
    [0.8, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.6, 0.8, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.7, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.6, 0.8, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.7, 0.0],
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.9],
])
_B = np.array([
    [0.5, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.5, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.5],
    [0.0, 0.0, 0.0],
])
_S2R = np.array([0, 1, 0, 1, 0, 0])
_NOISE = np.array([1.0, 2.0, 1.0, 2.0, 1.0, 1.0])  # x noise.std = noise * _NOISE
_A2R = np.array([1, 0, 0])


class CausalChainEnv(gym.Env):
    metadata = {"render_modes": []}

    observation_labels = [f"x{i}" for i in range(6)]
    action_labels = [f"u{i}" for i in range(3)]

    def __init__(self, noise: float = 0.1):
        self.noise = float(noise)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32)
        self._s = np.zeros(6)

    @staticmethod
    def true_masks() -> dict[str, np.ndarray]:
        return {"s2r": _S2R.copy(), "a2r": _A2R.copy(),
                "s2s": (_A.T != 0).astype(int), "a2s": (_B.T != 0).astype(int)}

    @staticmethod
    def reward(s: np.ndarray, a: np.ndarray) -> np.ndarray:
        return s[..., 1] + np.tanh(2.0 * s[..., 3]) - 2.0 * (a[..., 0] - 0.5) ** 2

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._s = self.np_random.normal(0.0, 0.5, size=6)
        return self._s.astype(np.float32), {}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        r = float(self.reward(self._s, a))
        self._s = _A @ self._s + _B @ a + self.noise * _NOISE * self.np_random.normal(size=6)
        return self._s.astype(np.float32), r, False, False, {}


gym.register(id="grd_viz/CausalChain-v0", entry_point=CausalChainEnv, max_episode_steps=50)
