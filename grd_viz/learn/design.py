"""The data of the evidence (:mod:`grd_viz.learn.evidence`): a buffer's finished episodes as
arrays, the placebos built from them, and the step design the candidates' models are fitted on.

The step design has one block of :data:`BLOCK` columns per input (the first :data:`BASIS` its
basis, the targets of its own model; the rest what the others' models read of it), the
products of every two inputs where the ``"pairs"`` family is asked for, and a few global columns.
Its Gram matrix over every step and its episode means are kept, so a fitted model's residual of an
episode's mean is one product. Nothing of size steps x columns is ever held whole: the rows
are built and summed a chunk of episodes at a time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: The knots of an input's hinges: max(z - k, 0) and max(-z - k, 0) for each k > 0, max(z, 0) for 0.
KNOTS = (1.0, 0.0, 0.5, 2.0)
#: An input's step features: its basis (z, z^2 and the hinges at KNOTS of its standardised value, a
#: piecewise-linear spline with a quadratic: the targets of its own model and the return model's
#: features), lags -2..+2, backward and forward moving averages, its episode mean, and z times the
#: episode's position in the buffer.


def n_basis(knots: tuple = KNOTS, cube: bool = False) -> int:
    """The number of basis functions of an input with hinges at ``knots`` (and z^3 with ``cube``)."""
    return 2 + int(cube) + sum(2 if k > 0 else 1 for k in knots)


BASIS = n_basis(KNOTS)
WINDOWS = (3, 10, 30)
#: The columns of an input's block beyond its basis.
FEATURES = 4 + 2 * len(WINDOWS) + 2
BLOCK = BASIS + FEATURES
#: The global columns: a constant, the episode's position in the buffer and its square, the step's
#: time in its episode and its square.
GLOBAL = 5
#: Further feature families, measured on the development draws (``bench/evidence.py dev``), and the
#: columns each adds to an input's block of nb basis functions: "lagbasis" the basis but z at lags
#: -1 and +1, "cube" z^3, "epbasis" the episode means of the basis but z (whose mean the block
#: holds), "pairs" none (the products of every two inputs at the step, each a column shared by the
#: two, after the blocks).
MORE = {"lagbasis": lambda nb: 2 * (nb - 1), "cube": lambda nb: 1, "epbasis": lambda nb: nb - 1,
        "pairs": lambda nb: 0}
#: Rows of the design built at once.
CHUNK_ROWS = 20_000


@dataclass
class Episodes:
    """A buffer's finished episodes, in order: every step's standardised inputs (states, then
    actions) and each episode's standardised per-step return y = (R/T - mean) / std."""

    z: np.ndarray        # (N, D) float64
    start: np.ndarray    # (E,) first row of each episode
    length: np.ndarray   # (E,)
    y: np.ndarray        # (E,)
    index: np.ndarray    # (E,) the buffer's episode index
    position: np.ndarray  # (E,) the episode's place in the buffer, standardised (the policy changes)
    mean: np.ndarray | float = 0.0  # (D,) the raw inputs' mean: z = (x - mean) / scale
    scale: np.ndarray | float = 1.0  # (D,) their standard deviation (1 where an input is constant)

    @property
    def n_episodes(self) -> int:
        return len(self.y)

    @property
    def n_inputs(self) -> int:
        return self.z.shape[1]


def episodes_of(buffer) -> Episodes:
    """The buffer's finished episodes, in order (its episode table's)."""
    keys = sorted(buffer.episodes)
    spans = [buffer.episodes[k] for k in keys]
    lengths = np.array([length for _, length, _ in spans], np.int64)
    rows = (np.concatenate([(s + np.arange(length)) % buffer.capacity for s, length, _ in spans]) if spans
            else np.zeros(0, np.int64))
    x = np.concatenate([buffer.obs[rows], buffer.act[rows]], axis=1).astype(np.float64)
    mean, std = (x.mean(0), x.std(0)) if len(x) else (np.zeros(x.shape[1]), np.ones(x.shape[1]))
    scale = np.where(std > 1e-8, std, 1.0)
    z = (x - mean) / scale
    E = len(spans)
    start = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64) if E else np.zeros(0, np.int64)
    target = np.array([r / length for (_, length, r) in spans], np.float64)
    y = (target - target.mean()) / (target.std() if E > 1 and target.std() > 0 else 1.0) if E else target
    rank = np.arange(E, dtype=np.float64)
    position = (rank - rank.mean()) / (rank.std() if E > 1 else 1.0)
    return Episodes(z, start, lengths, y, np.array(keys, np.int64), position, mean, scale)


def episode_of_rows(ep: Episodes) -> np.ndarray:
    return np.repeat(np.arange(ep.n_episodes), ep.length)


# ---------------------------------------------------------------------------- placebos
#: The placebos: non-parents by construction, each built from one input of the run. A shadow is
#: the input's values in another episode (independent of everything in this one); the structured
#: ones keep the within-episode dependence a real non-parent has on the inputs: an echo
#: 0.9 z(t-1), a nonlinear lead tanh(1.5 z(t+1)), a slow copy (z's moving average over its last 10
#: steps), each plus noise taken from another episode (a shadow of another input).
PLACEBO_KINDS = ("shadow", "echo", "lead", "slow")
STRUCTURED = ("echo", "lead", "slow")


def _derangement(n: int, rng: np.random.Generator) -> np.ndarray:
    if n < 2:
        return np.arange(n)
    while True:
        p = rng.permutation(n)
        if not np.any(p == np.arange(n)):
            return p


def _shadow(ep: Episodes, col: np.ndarray, perm: np.ndarray) -> np.ndarray:
    """``col`` (N,) as it was in another episode: episode e takes episode perm[e]'s values, step
    by step (cycled over that episode's length)."""
    out = np.empty_like(col)
    for e in range(ep.n_episodes):
        s, n = ep.start[e], ep.length[e]
        src = perm[e]
        out[s:s + n] = col[ep.start[src] + np.arange(n) % ep.length[src]]
    return out


def _within(ep: Episodes, col: np.ndarray, shift: int) -> np.ndarray:
    """``col`` shifted by ``shift`` steps within each episode (the first or last value repeated)."""
    t = np.arange(len(col)) - np.repeat(ep.start, ep.length)
    last = np.repeat(ep.length, ep.length) - 1
    return col[np.arange(len(col)) - t + np.clip(t + shift, 0, last)]


def _within_folds(folds: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A derangement of the episodes that keeps each in its fold, one cycle through each: a placebo
    of episode e takes its values from an episode the return model of e's fold was not fitted on
    either (from any other episode, that model's fit would carry them), and no two episodes swap
    (a pair's products would be correlated): otherwise the test would reject too often. Each fold
    needs at least 3 episodes (:func:`grd_viz.learn.evidence.fold_of`)."""
    perm = np.arange(len(folds))
    for k in np.unique(folds):
        idx = rng.permutation(np.flatnonzero(folds == k))
        perm[idx] = np.roll(idx, 1)  # one cycle through the fold: no two episodes swap values
    return perm


def _other(j: int, D: int, rng: np.random.Generator) -> int:
    """Another of the D inputs than j, at random (j itself where it is the only one)."""
    return (j + 1 + int(rng.integers(0, D - 1))) % D if D > 1 else j


def _noise(ep: Episodes, j: int, folds: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A placebo's noise for input j: another input's values in another episode of the same fold."""
    return _shadow(ep, ep.z[:, _other(j, ep.n_inputs, rng)], _within_folds(folds, rng))


def placebos(ep: Episodes, rng: np.random.Generator, folds: np.ndarray | None = None,
             draws: int = 3, mix: bool = False) -> tuple[np.ndarray, list[str], list[int]]:
    """``draws`` placebos of every kind for every input, each with its own noise: (N, 4 draws D)
    standardised series, their kinds, and the input each is built from. Several draws make a
    run's placebo rates precise enough to say whether it is calibrated. Their values from another
    episode come from one of the same fold of ``folds`` (one fold: any other)."""
    D = ep.n_inputs
    folds = np.zeros(ep.n_episodes, np.int64) if folds is None else folds
    cols, kinds, sources = [], [], []

    def add(c: np.ndarray, kind: str, j: int) -> None:
        cols.append((c - c.mean()) / (c.std() if c.std() > 1e-12 else 1.0))
        kinds.append(kind)
        sources.append(j)

    for j in range(D):
        z = ep.z[:, j]
        for _ in range(draws):
            noise = _noise(ep, j, folds, rng)
            made = {"shadow": _shadow(ep, z, _within_folds(folds, rng)),
                    "echo": 0.9 * _within(ep, z, -1) + 0.44 * noise,
                    "lead": np.tanh(1.5 * _within(ep, z, 1)) + 0.5 * noise,
                    "slow": _moving(ep, z, 10, backward=True) + 0.3 * noise}
            for kind in PLACEBO_KINDS:
                add(made[kind], kind, j)
    if mix and D > 1:  # a nonlinear function of two inputs at once, as a policy's inverse is
        for j in range(D):
            for _ in range(draws):
                k = _other(j, D, rng)
                noise = _noise(ep, j, folds, rng)
                add(np.tanh(1.5 * (ep.z[:, j] + ep.z[:, k]) / np.sqrt(2)) + 0.5 * noise, "mix", j)
    return (np.stack(cols, 1) if cols else np.zeros((len(ep.z), 0))), kinds, sources


def _moving(ep: Episodes, z: np.ndarray, k: int, backward: bool) -> np.ndarray:
    """The mean of ``z`` over the ``k`` steps before (``backward``) or after each step, within its
    episode; at an episode's edge, over those there are (the step itself where there are none)."""
    n = len(z)
    r = np.arange(n)
    s0 = np.repeat(ep.start, ep.length)
    end = s0 + np.repeat(ep.length, ep.length)
    S = np.concatenate([[0.0], np.cumsum(z, axis=0)])
    a, b = (np.maximum(r - k, s0), r) if backward else (r + 1, np.minimum(r + 1 + k, end))
    count = b - a
    return np.where(count > 0, (S[b] - S[a]) / np.maximum(count, 1), z)


# ---------------------------------------------------------------------------- the step design
def basis(z: np.ndarray, first: int = BASIS, knots: tuple = KNOTS, cube: bool = False) -> np.ndarray:
    """(..., first): the first ``first`` of z, z^2 (z^3 with ``cube``) and the hinges at ``knots``
    of a standardised input."""
    cols = [z, z ** 2] + ([z ** 3] if cube else [])
    for k in knots:
        if len(cols) >= first:
            break
        cols += [np.maximum(z - k, 0.0), np.maximum(-z - k, 0.0)] if k > 0 else [np.maximum(z, 0.0)]
    return np.stack(cols[:first], axis=-1)


class StepDesign:
    """The step features of every input (and of the placebos' bases), summed per fold."""

    def __init__(self, ep: Episodes, folds: np.ndarray, extra: np.ndarray | None = None, drop: tuple = (),
                 more: tuple = (), extra_basis: int = 2, knots: tuple = KNOTS, cube: bool = False):
        """``folds``: (E,) the fold of each episode; ``extra``: (N, m) series whose bases are
        targets only (the placebos): the first ``extra_basis`` functions of each (what the test
        reads), their cross Gram with the design and their episode means. ``more``: further
        feature families (:data:`MORE`); ``knots``: those of the inputs' hinges; ``cube``: z^3 is
        the third function of every basis (before the hinges)."""
        self.ep, self.folds, self.drop, self.more = ep, folds, drop, tuple(more)
        self.knots, self.cube, self.nb = tuple(knots), bool(cube), n_basis(knots, cube)
        self.extra_basis = int(extra_basis)
        self.K = int(folds.max()) + 1 if len(folds) else 0
        D = ep.n_inputs
        self.width = self.nb + FEATURES + sum(MORE[m](self.nb) for m in self.more)
        self.pairs = [(i, k) for i in range(D) for k in range(i + 1, D)] if "pairs" in self.more else []
        self.P = D * self.width + len(self.pairs) + GLOBAL
        self.G = np.zeros((self.K, self.P, self.P))  # the Gram of each fold's rows
        m = 0 if extra is None else extra.shape[1]
        self.C = np.zeros((self.K, self.P, self.extra_basis * m))  # the design against the extras' bases
        self.M = np.zeros((ep.n_episodes, self.P))       # episode means of the design
        self.Mx = np.zeros((ep.n_episodes, self.extra_basis * m))   # and of the extras' bases
        self.var = np.zeros(self.P)                      # each column's variance over all steps
        self._build(extra)

    def block(self, j: int) -> np.ndarray:
        """The columns of input j: its block, and the products it enters."""
        own = np.arange(j * self.width, (j + 1) * self.width)
        if not self.pairs:
            return own
        base = self.ep.n_inputs * self.width
        return np.concatenate([own, [base + n for n, (a, b) in enumerate(self.pairs) if j in (a, b)]]).astype(np.int64)

    def targets(self, j: int) -> np.ndarray:
        """Input j's basis: the first ``nb`` columns of its block."""
        return np.arange(j * self.width, j * self.width + self.nb)

    def chunks(self):
        """(rows, X): the design's rows a chunk of whole episodes at a time (lags and averages stay
        within them), every column as the Gram holds it."""
        ep = self.ep
        episode = episode_of_rows(ep)
        t = np.arange(len(ep.z)) - np.repeat(ep.start, ep.length)
        tau = t / max(int(ep.length.max()) if len(ep.length) else 1, 1)
        pos = ep.position[episode]
        e0 = 0
        while e0 < ep.n_episodes:
            e1, rows = e0, 0
            while e1 < ep.n_episodes and (rows == 0 or rows + ep.length[e1] <= CHUNK_ROWS):
                rows += ep.length[e1]
                e1 += 1
            sl = slice(ep.start[e0], ep.start[e1 - 1] + ep.length[e1 - 1])
            glob = np.stack([np.ones(rows), pos[sl], pos[sl] ** 2, tau[sl], tau[sl] ** 2], 1)
            X = np.concatenate([self._features(ep, e0, e1, self.more, self.knots, self.cube), glob], 1)
            if self.drop:
                X[:, self._dropped()] = 0.0
            yield sl, X
            e0 = e1

    def _build(self, extra) -> None:
        ep = self.ep
        episode = episode_of_rows(ep)
        total, sumsq, n = np.zeros(self.P), np.zeros(self.P), len(ep.z)
        for sl, X in self.chunks():
            ep_rows = episode[sl]
            B = (basis(extra[sl], self.extra_basis, self.knots, self.cube).reshape(len(X), -1)
                 if extra is not None else None)
            for k in np.unique(self.folds[ep_rows]):
                keep = self.folds[ep_rows] == k
                Xk = X[keep]
                self.G[k] += Xk.T @ Xk
                if B is not None:
                    self.C[k] += Xk.T @ B[keep]
            np.add.at(self.M, ep_rows, X)
            if B is not None:
                np.add.at(self.Mx, ep_rows, B)
            total += X.sum(0)
            sumsq += (X ** 2).sum(0)
        self.M /= ep.length[:, None]
        if extra is not None:
            self.Mx /= ep.length[:, None]
        self.var = np.maximum(sumsq / max(n, 1) - (total / max(n, 1)) ** 2, 0.0)
        self.Gsum = self.G.sum(0)
        self.Csum = self.C.sum(0)

    def _dropped(self) -> np.ndarray:
        b = self.nb
        groups = {"lags": range(b, b + 4), "ma": range(b + 4, b + 4 + 2 * len(WINDOWS)),
                  "forward": range(b + 2, b + 4),
                  "mafwd": range(b + 4 + len(WINDOWS), b + 4 + 2 * len(WINDOWS)),
                  "mean": [b + FEATURES - 2], "drift": [b + FEATURES - 1]}
        cols = [j * self.width + c for j in range(self.ep.n_inputs) for g in self.drop for c in groups[g]]
        return np.array(cols, np.int64)

    @staticmethod
    def _features(ep: Episodes, e0: int, e1: int, more: tuple = (), knots: tuple = KNOTS,
                  cube: bool = False) -> np.ndarray:
        """(rows, D * width + pairs): the blocks of every input over episodes e0..e1-1, input by
        input, then the products of every two inputs (with ``"pairs"`` in ``more``)."""
        r0 = ep.start[e0]
        sub = Episodes(ep.z[r0:ep.start[e1 - 1] + ep.length[e1 - 1]], ep.start[e0:e1] - r0, ep.length[e0:e1],
                       ep.y[e0:e1], ep.index[e0:e1], ep.position[e0:e1], ep.mean, ep.scale)
        z = sub.z
        nb = n_basis(knots, cube)
        cols = [basis(z, nb, knots, cube)]
        cols += [np.stack([_within(sub, z[:, j], s) for j in range(z.shape[1])], 1)[..., None] for s in (-1, -2, 1, 2)]
        cols += [np.stack([_moving(sub, z[:, j], k, back) for j in range(z.shape[1])], 1)[..., None]
                 for back in (True, False) for k in WINDOWS]
        means = np.repeat(np.stack([z[s:s + n].mean(0) for s, n in zip(sub.start, sub.length)]), sub.length, axis=0)
        pos = np.repeat(sub.position, sub.length)
        cols += [means[..., None], (z * pos[:, None])[..., None]]
        if "lagbasis" in more:  # the rest of the basis at lags -1 and +1
            for sh in (-1, 1):
                lagged = np.stack([_within(sub, z[:, j], sh) for j in range(z.shape[1])], 1)
                cols.append(basis(lagged, nb, knots, cube)[..., 1:])
        if "cube" in more:
            cols.append((z ** 3)[..., None])
        if "epbasis" in more:  # the return model's features, so the residual is orthogonal to them
            b = basis(z, nb, knots, cube)[..., 1:]
            cols.append(np.repeat(np.stack([b[s:s + n].mean(0) for s, n in zip(sub.start, sub.length)]),
                                  sub.length, axis=0))
        X = np.concatenate(cols, axis=-1).reshape(len(z), -1)
        if "pairs" in more:
            i, k = np.triu_indices(z.shape[1], 1)
            X = np.concatenate([X, z[:, i] * z[:, k]], 1)
        return X

    def _precision(self) -> np.ndarray:
        """The inverse of the Gram of every step (a little ridge on every column, for the collinear
        lags and averages): the regression of any block on all the other columns is a product with
        it (for a precision matrix S, the coefficients of block J on the rest are
        -(S_JJ^-1 S_J,rest)^T), so one inverse serves every candidate and group."""
        if not hasattr(self, "_S"):
            ridge = 1e-7 * np.maximum(self.var, 1e-12) * max(len(self.ep.z), 1)  # numerical only
            self._S = np.linalg.inv(self.Gsum + np.diag(ridge))
        return self._S

    def residuals(self, own: np.ndarray, targets: np.ndarray | None = None, extra: np.ndarray | None = None,
                  ) -> np.ndarray:
        """(E, k): each episode's mean residual of ``targets`` (design columns, all within ``own``)
        or of ``extra`` (columns of the extras' bases), regressed on every design column but
        ``own``, fitted on every step. No return is involved, so no episode needs to be held out:
        fitted on all of them, the residual is orthogonal (weighted by length) to every episode-level
        feature of the others, where a return model's error lies."""
        pred = np.setdiff1d(np.arange(self.P), own)
        S = self._precision()
        if targets is not None:  # the block's regression on the rest, read off the precision
            coef = -np.linalg.solve(S[np.ix_(own, own)], S[np.ix_(own, pred)])  # (own, pred)
            beta = coef[[int(np.flatnonzero(own == t)[0]) for t in targets]].T
            means = self.M[:, targets]
        else:  # the extras on every design column (own is empty)
            if len(own):
                raise ValueError("extras are regressed on every design column")
            beta = S @ self.Csum[:, extra]
            means = self.Mx[:, extra]
        return means - self.M[:, pred] @ beta

    def predictability(self, j: int) -> float:
        """The share of input j's step variance (its z) that the other inputs' features explain."""
        own, target = self.block(j), self.targets(j)[:1]
        pred = np.setdiff1d(np.arange(self.P), own)
        G = self.Gsum
        A = G[np.ix_(pred, pred)] + np.diag(1e-7 * np.maximum(self.var[pred], 1e-12) * max(len(self.ep.z), 1))
        b = G[np.ix_(pred, target)]
        beta = np.linalg.solve(A, b)
        n = max(len(self.ep.z), 1)
        tss = float(G[target[0], target[0]])  # z has mean 0 over all steps
        rss = tss - float((b.T @ beta)[0, 0])
        return float(np.clip(1.0 - rss / max(tss, 1e-300), 0.0, 1.0)) if n else 0.0
