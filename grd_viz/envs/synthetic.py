"""A small env whose causal structure is known exactly, so structure recovery can be tested.

``grd_viz/CausalChain-v0``: 6 state dims, 3 action dims, 50-step episodes, linear-Gaussian
dynamics and a mildly nonlinear reward of two state dims and one action dim::

    x0' = 0.8 x0 + 0.5 u0            x3' = 0.8 x3 + 0.6 x2
    x1' = 0.8 x1 + 0.6 x0            x4' = 0.7 x4 + 0.5 u2      (never reaches the reward)
    x2' = 0.7 x2 + 0.5 u1            x5' = 0.9 x5               (pure noise)
    r   = x1 + tanh(2 x3) - 2 (u0 - 0.5)^2

each x' with Gaussian noise of std 0.1, except the reward parents x1 and x3 (std 0.2: they vary
on their own too, so they are not mere echoes of their parents x0 and x2). True reward parents:
x1, x3 and u0; the compact policy state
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


class RandomMDPEnv(gym.Env):
    """``grd_viz/RandomMDP-v0``: a sparse linear-Gaussian MDP drawn from ``structure_seed``, with
    the traits of a real task that ``CausalChain`` lacks: 200-step episodes, a small quadratic
    cost on every action (like MuJoCo's control cost, so every action is a reward parent), reward
    parents that have parents of their own, and a distractor that echoes a reward parent one step
    later. Its draw was fixed before any run was made on it; nothing about it is tuned.

    For ``structure_seed`` s: 8 state dims, 3 actions. Each state dim keeps 0.75-0.9 of itself and
    takes one other dim (weight +-0.3..0.6) with probability 1/2; each action drives one or two
    dims (0.5). Three dims with a parent are the reward parents, r = sum_i w_i g_i(x_i) - 0.1 |u|^2
    with w_i in +-0.5..1.5 and g_i the identity or tanh(2 x). One dim that is no reward parent
    becomes the distractor, x_d' = 0.9 x_p + noise for a reward parent p. Noise std 0.1 on every dim.
    ``reward_scale`` multiplies r (the parents stay the same): a task of another return scale.

    Further traits, each drawn from a second generator of the same seed so that the defaults give
    exactly the draw above: ``reward_parents`` state dims (instead of 3), ``distractors`` echoes
    (instead of 1, each of a reward parent, never of another echo), and ``action_terms``:
    ``"quadratic"`` (the 0.1 |u|^2 cost above) or ``"mixed"``, where each action adds either a
    weak quadratic cost ``-w u^2`` or a weak linear term ``+-w u``, with w in 0.02..0.2. Every action
    stays a reward parent. ``interaction``: the reward also has a product ``v x_i x_j`` of two of its
    state parents (v in +-0.5..1.0, from a third generator of the seed), which a reward additive in
    its inputs cannot carry; the parents stay the same.
    """

    metadata = {"render_modes": []}

    def __init__(self, structure_seed: int = 1, state_dims: int = 8, action_dims: int = 3, noise: float = 0.1,
                 reward_scale: float = 1.0, reward_parents: int = 3, distractors: int = 1,
                 action_terms: str = "quadratic", interaction: bool = False):
        if action_terms not in ("quadratic", "mixed"):
            raise ValueError(f"action_terms must be 'quadratic' or 'mixed', got {action_terms!r}")
        if int(reward_parents) < 1 or int(distractors) < 0:
            raise ValueError("reward_parents must be >= 1 and distractors >= 0")
        g = np.random.default_rng(int(structure_seed))
        g2 = np.random.default_rng([int(structure_seed), 2])  # the traits beyond the first draw
        d, k = int(state_dims), int(action_dims)
        A = np.diag(g.uniform(0.75, 0.9, d))
        for i in range(d):
            if g.random() < 0.5:
                j = int(g.choice([j for j in range(d) if j != i]))
                A[i, j] = g.choice([-1, 1]) * g.uniform(0.3, 0.6)
        B = np.zeros((d, k))
        for a in range(k):
            for i in g.choice(d, size=int(g.integers(1, 3)), replace=False):
                B[i, a] = 0.5
        has_parent = [i for i in range(d) if np.count_nonzero(A[i]) > 1 or B[i].any()]
        parents = sorted(int(i) for i in g.choice(has_parent, size=min(int(reward_parents), len(has_parent)),
                                                  replace=False))
        others = [i for i in range(d) if i not in parents]
        echoes: list[tuple[int, int]] = []  # (distractor, the reward parent it echoes)
        if distractors >= 1 and others:
            echoes.append((int(g.choice(others)), int(g.choice(parents))))
        for _ in range(int(distractors) - 1):
            free = [i for i in others if i not in [e for e, _ in echoes]]
            if not free:
                break
            echoes.append((int(g2.choice(free)), int(g2.choice(parents))))
        for distractor, echoed in echoes:
            A[distractor] = 0.0
            A[distractor, echoed] = 0.9
            B[distractor] = 0.0
        rho = max(abs(np.linalg.eigvals(A)))
        if rho >= 0.95:  # keep the chain stable
            A *= 0.95 / rho
        self._A, self._B, self.noise, self.reward_scale = A, B, float(noise), float(reward_scale)
        self._parents = parents
        self._w = g.choice([-1, 1], size=len(parents)) * g.uniform(0.5, 1.5, size=len(parents))
        self._tanh = g.random(len(parents)) < 0.5
        self.echoes = echoes
        self.distractor, self.echoed = echoes[0] if echoes else (-1, -1)
        # per action: the weight of its quadratic cost and of its linear term
        self._mixed = action_terms == "mixed"
        if action_terms == "quadratic":
            self._quad, self._lin = np.full(k, 0.1), np.zeros(k)
        else:
            w = g2.uniform(0.02, 0.2, size=k)
            linear = g2.random(k) < 0.5
            self._quad = np.where(linear, 0.0, w)
            self._lin = np.where(linear, g2.choice([-1, 1], size=k) * w, 0.0)
        # the product term: two distinct state parents and its weight (none: an empty pair)
        self.interaction: tuple[int, ...] = ()
        self._v = 0.0
        if interaction and len(parents) >= 2:
            g3 = np.random.default_rng([int(structure_seed), 3])
            self.interaction = tuple(int(i) for i in g3.choice(parents, size=2, replace=False))
            self._v = float(g3.choice([-1, 1]) * g3.uniform(0.5, 1.0))
        self.observation_labels = [f"x{i}" for i in range(d)]
        self.action_labels = [f"u{i}" for i in range(k)]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(d,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(k,), dtype=np.float32)
        self._s = np.zeros(d)

    def true_masks(self) -> dict[str, np.ndarray]:
        s2r = np.zeros(self._A.shape[0], int)
        s2r[self._parents] = 1
        return {"s2r": s2r, "a2r": np.ones(self._B.shape[1], int),
                "s2s": (self._A.T != 0).astype(int), "a2s": (self._B.T != 0).astype(int)}

    def states_given_others(self, obs: np.ndarray, act: np.ndarray, dims) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """The exact law of each state dim j in ``dims`` at every step of episodes ``obs`` (E, T, d)
        and ``act`` (E, T, k) given every other input of the episode (the other dims' whole
        trajectories and every action): {j: (its mean (E, T), its variance (T,))}. Exact where the
        actions do not depend on the episode's states (replayed from another episode, or open
        loop): given them the states are jointly Gaussian (s_0 ~ N(0, 0.5^2 I), s' = A s +
        B clip(a) + noise), so x_j's trajectory given the other dims' is Gaussian, its mean linear
        in them."""
        A, B, d = self._A, self._B, self._A.shape[0]
        E, T = obs.shape[0], obs.shape[1]
        # the random part's covariance: C_t = Cov(s_t), Cov(s_u, s_t) = A^(u-t) C_t for u >= t
        C = np.empty((T, d, d))
        C[0] = 0.25 * np.eye(d)
        for t in range(1, T):
            C[t] = A @ C[t - 1] @ A.T + self.noise ** 2 * np.eye(d)
        S = np.zeros((T, d, T, d))
        P = C.copy()  # A^k C_t at lag k
        for k in range(T):
            t = np.arange(T - k)
            S[t + k, :, t, :] = P[: T - k]
            S[t, :, t + k, :] = np.swapaxes(P[: T - k], 1, 2)
            P = np.einsum("ab,tbc->tac", A, P)
        S = S.reshape(T * d, T * d)
        # the mean given the actions: m_0 = 0, m_(t+1) = A m_t + B clip(a_t)
        m = np.zeros((E, T, d))
        a = np.clip(act, -1.0, 1.0)
        for t in range(1, T):
            m[:, t] = m[:, t - 1] @ A.T + a[:, t - 1] @ B.T
        dev = (obs - m).reshape(E, T * d)
        Q = np.linalg.inv(S)  # the precision: x_j's law given the rest is read off its rows
        Q = (Q + Q.T) / 2
        out = {}
        for j in dims:
            own = np.arange(T) * d + int(j)
            rest = np.setdiff1d(np.arange(T * d), own)
            cov = np.linalg.inv(Q[np.ix_(own, own)])  # (T, T): the conditional covariance
            gain = -cov @ Q[np.ix_(own, rest)]
            out[int(j)] = (m[:, :, int(j)] + dev[:, rest] @ gain.T, np.maximum(np.diag(cov), 0.0))
        return out

    def reward(self, s: np.ndarray, a: np.ndarray) -> float:
        x = s[self._parents]
        terms = np.where(self._tanh, np.tanh(2.0 * x), x)
        product = self._v * s[self.interaction[0]] * s[self.interaction[1]] if self.interaction else 0.0
        if self._mixed:
            return self.reward_scale * float(self._w @ terms + product - self._quad @ a ** 2 + self._lin @ a)
        return self.reward_scale * float(self._w @ terms + product - 0.1 * np.sum(a ** 2))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._s = self.np_random.normal(0.0, 0.5, size=self._A.shape[0])
        return self._s.astype(np.float32), {}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        r = self.reward(self._s, a)
        self._s = self._A @ self._s + self._B @ a + self.noise * self.np_random.normal(size=self._s.shape[0])
        return self._s.astype(np.float32), r, False, False, {}


gym.register(id="grd_viz/RandomMDP-v0", entry_point=RandomMDPEnv, max_episode_steps=200)
