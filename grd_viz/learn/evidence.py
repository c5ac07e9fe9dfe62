"""Evidence for every reward edge, decided on held-out episodes.

P(edge) is a training quantity: how far phi_cau's logits moved under L_rew's push and L_sp's pull.
It says nothing of whether the data could tell the edge apart. This module asks the data, on
episodes a model was not fitted on, for each input of the reward (each state dim, each action):
do the returns need it, beside the others, and how much of them does it explain?

- **Return models refitted for any set of inputs**: a Markovian reward additive in its inputs,
  r(x) = sum_i g_i(x_i), with each g_i in a small basis of the standardised input (z, z^2 and two
  hinges), sums over an episode to a linear function of the episode's mean basis values; a ridge
  regression of the standardised per-step return y = (R/T - mean) / std on them is refitted in
  closed form for any set of inputs, so the models with and without an edge differ by that
  edge alone (the same penalty for both). The test is the same at any return scale.
- **Held-out episodes**: the episodes are halved at random several times (``splits``); a model is
  fitted on one half and tested on the other, where, given the fit, the episodes are independent
  and the test is exact (Lei et al. 2018's split LOCO). The p-values of the halvings are
  aggregated by twice their median, valid however they depend on each other (Meinshausen, Meier
  and Buehlmann 2009). (Cross-fitting, which pools every fold's held-out scores into one test,
  rejects too often: for an edge of no effect the folds' models share most of their data.)
- **Per edge, an encompassing test** (Harvey, Leybourne and Newbold 1998), in its regression form:
  on the test half, y = a + b P + l (F - P) + u for the forecasts without (P) and with (F) the
  edge; l > 0 says F holds something P does not, beyond a recalibration of P. Its one-sided t
  (HC3 standard errors, Student t) gives p. It needs fewer episodes than comparing squared errors
  (leave-one-covariate-out) for the same power.
- **Backward elimination**: from every input, the least significant edge is dropped while one
  has p >= alpha, and the rest tested again; an echo of a parent or a parent of a parent falls
  out this way. Every input is then tested against the final set (kept ones by removal, dropped
  ones by addition).
- **The effect**: the share of the held-out returns' variance the edge alone explains (the drop in
  the residual sum of squares when F - P joins the regression, signed by its coefficient), with a
  90% interval from resampling episodes; the run's **floor** is the smallest share this run
  detects four times in five, from the final set's held-out error and the test halves' size.
- **Placebos** (Boruta's shadow features): each input again, its values taken from another
  episode, through the same model and the same test: their p-values say whether the test is
  calibrated on this run.
- **The actions as a group**: the actions not confirmed one by one, tested together, so that
  costs too weak to show alone but needed together are reported.

Each edge gets one state:

- ``confirmed``: significant after Benjamini-Hochberg at q (0.1) over every reward edge, and at
  alpha on its own, or an action of a group confirmed as one;
- ``supported``: p < alpha (0.05) uncorrected;
- ``undecided``: not significant, and its interval reaches the floor: an effect this run could see
  is still possible, and the test shows none: the data cannot decide the edge (bench/evidence.py
  measures how many of these are true parents: not significant is not absent);
- ``negligible``: not significant, and its interval lies below the floor: whether or not the edge
  is there, it explains less of the returns than this run can see.

The set the evidence decides is the confirmed edges; no state says an edge is absent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: The states of an edge, in the order of their codes in a run's history (a state is added at the end).
STATES = ("negligible", "undecided", "supported", "confirmed", "in a confirmed group")
#: What each state means, in words (every view explains the states with these).
STATE_WORDS = {
    "confirmed": "significant after Benjamini-Hochberg over every reward edge, and at p < 0.05 on its own",
    "in a confirmed group": "not significant alone, but the group it was tested in is confirmed: the data cannot "
                            "tell its members apart",
    "supported": "p < 0.05 uncorrected",
    "undecided": "not significant, and its interval reaches the floor: an effect this run could see is still "
                 "possible (not significant is not absent)",
    "negligible": "not significant, and its interval lies below the floor: whether there or not, it explains less "
                  "than this run can see",
}
#: Where an evidence's episodes came from, in words.
SOURCES = {"buffer": "of the run's buffer", "collected": "collected by the checkpoint's own stochastic policy"}
Z_ALPHA, Z_POWER = 1.6448536269514722, 0.8416212335729143  # one-sided 5%, 80% power
NO_EVIDENCE = -1  # the state code of an evaluation without evidence (too few episodes)


class UnknownState(ValueError):
    """Stored evidence in a state (or from a source) this version does not name."""


# ---------------------------------------------------------------------------- statistics
def t_sf(t: np.ndarray, df: int) -> np.ndarray:
    """P(T > t) for Student's t with ``df`` degrees of freedom (the regularized incomplete beta,
    by continued fraction: no scipy)."""
    t = np.asarray(t, np.float64)
    x = df / (df + t ** 2)
    half = 0.5 * _betainc(df / 2.0, 0.5, x)
    return np.where(t > 0, half, 1.0 - half)


def _betainc(a: float, b: float, x: np.ndarray) -> np.ndarray:
    x = np.clip(np.asarray(x, np.float64), 0.0, 1.0)
    out = np.empty_like(x)
    lbeta = math.lgamma(a) + math.lgamma(b) - math.lgamma(a + b)
    for i, xi in np.ndenumerate(x):
        if xi <= 0.0 or xi >= 1.0:
            out[i] = xi
            continue
        front = math.exp(a * math.log(xi) + b * math.log1p(-xi) - lbeta)
        if xi < (a + 1) / (a + b + 2):
            out[i] = front * _betacf(a, b, xi) / a
        else:
            out[i] = 1.0 - front * _betacf(b, a, 1.0 - xi) / b
    return out


def _betacf(a: float, b: float, x: float) -> float:
    """Lentz's continued fraction for the incomplete beta function."""
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        m2 = 2 * m
        for num in (m * (b - m) * x / ((a + m2 - 1) * (a + m2)),
                    -(a + m) * (a + b + m) * x / ((a + m2) * (a + m2 + 1))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-12:
            break
    return h


def encompassing_p(y: np.ndarray, restricted: np.ndarray, full: np.ndarray) -> tuple[float, float]:
    """(t, one-sided p) of the encompassing regression y = a + b P + l (F - P) + u, l > 0: does the
    full forecast F add anything to the restricted P, beyond a recalibration of P? (P's own slope
    b absorbs a forecast that is merely shrunk or stretched: a model asked with one input more can
    change its scale without knowing more.) The t of l uses heteroskedasticity-robust (HC3)
    standard errors, against Student's t with n - 3 degrees of freedom."""
    n = len(y)
    if n < 6:
        return 0.0, 1.0
    X = np.column_stack([np.ones(n), restricted, full - restricted])
    try:
        XtX_inv = np.linalg.inv(X.T @ X)
    except np.linalg.LinAlgError:
        return 0.0, 1.0
    beta = XtX_inv @ X.T @ y
    u = y - X @ beta
    h = np.einsum("ij,jk,ik->i", X, XtX_inv, X)
    w = (u / np.clip(1 - h, 1e-6, None)) ** 2
    V = XtX_inv @ (X.T * w) @ X @ XtX_inv
    se = math.sqrt(V[2, 2]) if V[2, 2] > 0 else 0.0
    if se <= 0.0 or not math.isfinite(se):
        return 0.0, 1.0
    t = float(beta[2] / se)
    return t, float(t_sf(np.array([t]), n - 3)[0])


def normal_sf(z: float) -> float:
    return 0.5 * math.erfc(z / math.sqrt(2.0))


def _norm_ppf(p: float) -> float:
    """The standard normal's quantile (Acklam's rational approximation, refined by one Newton step)."""
    p = min(max(p, 1e-300), 1 - 1e-16)
    a = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02, 1.383577518672690e+02,
         -3.066479806614716e+01, 2.506628277459239e+00)
    b = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02, 6.680131188771972e+01,
         -1.328068155288572e+01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00, -2.549732539343734e+00,
         4.374664141464968e+00, 2.938163982698783e+00)
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00)
    if p < 0.02425:
        q = math.sqrt(-2 * math.log(p))
        x = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / \
            ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1)
    elif p > 1 - 0.02425:
        q = math.sqrt(-2 * math.log1p(-p))
        x = -(((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / \
            ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1)
    else:
        q = p - 0.5
        r = q * q
        x = (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q / \
            (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1)
    e = 0.5 * math.erfc(-x / math.sqrt(2)) - p
    return x - e * math.sqrt(2 * math.pi) * math.exp(x * x / 2)


def calibrated_errors(y: np.ndarray, forecast: np.ndarray) -> np.ndarray:
    """y minus its least-squares fit on a + b * forecast (a forecast's error once its scale is set)."""
    X = np.column_stack([np.ones(len(y)), forecast])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    return y - X @ coef


def benjamini_hochberg(p: np.ndarray, q: float) -> np.ndarray:
    """Which of the p-values pass Benjamini-Hochberg at FDR q."""
    p = np.asarray(p, np.float64)
    m = len(p)
    if not m:
        return np.zeros(0, bool)
    order = np.argsort(p)
    passed = p[order] <= q * np.arange(1, m + 1) / m
    k = int(np.max(np.nonzero(passed)[0])) + 1 if passed.any() else 0
    out = np.zeros(m, bool)
    out[order[:k]] = True
    return out


def _fit(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares coefficients and residual sums of squares of y on X, batched over leading axes."""
    XtX = np.einsum("...ni,...nj->...ij", X, X)
    Xty = np.einsum("...ni,...n->...i", X, y)
    coef = np.linalg.solve(XtX + 1e-12 * np.eye(X.shape[-1]), Xty[..., None])[..., 0]
    r = y - np.einsum("...ni,...i->...n", X, coef)
    return coef, np.einsum("...n,...n->...", r, r)


def share_draws(y: np.ndarray, restricted: np.ndarray, full: np.ndarray, rng: np.random.Generator,
                draws: int = 1000) -> tuple[float, np.ndarray]:
    """The share of the held-out returns' variance the edge alone explains, and ``draws`` of it
    from resampling episodes: the drop in the residual sum of squares when F - P joins a + b P
    (the encompassing regression's own measure), over the total sum of squares, signed by F - P's
    coefficient, so an edge of no effect is centred at 0 and one the forecast is better without
    falls below it."""
    def share(idx):
        yy, P, F = y[idx], restricted[idx], full[idx]
        one = np.ones_like(yy)
        _, r0 = _fit(np.stack([one, P], -1), yy)
        coef, r1 = _fit(np.stack([one, P, F - P], -1), yy)
        dev = yy - yy.mean(-1, keepdims=True)
        return np.sign(coef[..., 2]) * (r0 - r1) / np.maximum(np.einsum("...n,...n->...", dev, dev), 1e-300)

    n = len(y)
    return float(share(np.arange(n))), share(rng.integers(0, n, size=(draws, n)))


# ---------------------------------------------------------------------------- data
@dataclass
class Episodes:
    """A buffer's finished episodes as arrays: every step's inputs (states, then actions, then
    their placebos), each episode's standardised per-step return y = (R/T - mean) / std."""

    x: np.ndarray        # (N, 2 D) float32 standardised inputs; D = d_s + d_a, then D placebos
    episode: np.ndarray  # (N,) the row's episode (0..E-1)
    start: np.ndarray    # (E,) first row of each episode in x
    length: np.ndarray   # (E,)
    y: np.ndarray        # (E,) standardised R / T
    index: np.ndarray    # (E,) the buffer's episode index (stable: the fold of an episode never changes)
    n_real: int          # D

    @property
    def n_episodes(self) -> int:
        return len(self.y)


def episodes_of(buffer, seed: int = 0) -> Episodes:
    """The buffer's finished episodes, in order; each input's placebo is its own values in another
    episode (a fixed random derangement), step by step (cycled over that episode's length)."""
    keys = sorted(buffer.episodes)
    spans = [buffer.episodes[k] for k in keys]
    lengths = np.array([length for _, length, _ in spans], np.int64)
    rows = np.concatenate([(s + np.arange(length)) % buffer.capacity for s, length, _ in spans]) if spans else \
        np.zeros(0, np.int64)
    real = np.concatenate([buffer.obs[rows], buffer.act[rows]], axis=1).astype(np.float64)
    E = len(spans)
    start = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64) if E else np.zeros(0, np.int64)
    perm = _derangement(E, np.random.default_rng([seed, 17]))
    placebo = np.empty_like(real)
    for e in range(E):
        src = perm[e]
        t = np.arange(lengths[e]) % lengths[src]
        placebo[start[e]:start[e] + lengths[e]] = real[start[src] + t]
    mean, std = real.mean(0) if len(real) else 0.0, real.std(0) if len(real) else 1.0
    std = np.where(std > 1e-8, std, 1.0)
    x = (np.concatenate([real, placebo], axis=1) - np.concatenate([mean, mean])) / np.concatenate([std, std])
    target = np.array([r / length for (_, length, r) in spans], np.float64)
    tstd = target.std() if E > 1 and target.std() > 0 else 1.0
    y = (target - target.mean()) / tstd if E else target
    episode = np.repeat(np.arange(E), lengths)
    return Episodes(x.astype(np.float32), episode, start, lengths, y, np.array(keys, np.int64), real.shape[1])


def _derangement(n: int, rng: np.random.Generator) -> np.ndarray:
    if n < 2:
        return np.arange(n)
    while True:
        p = rng.permutation(n)
        if not np.any(p == np.arange(n)):
            return p


# ---------------------------------------------------------------------------- the reward models
BASIS = ("z", "z^2", "max(z - 1, 0)", "max(-z - 1, 0)")  # of each standardised input z, per step


def episode_features(ep: Episodes) -> np.ndarray:
    """(E, 2 D, len(BASIS)): each episode's mean over its steps of each input's basis functions.
    A Markovian reward additive in its inputs, r(x) = sum_i g_i(x_i), sums over an episode to a
    linear function of these, so a return model over them is refitted exactly for any set of
    inputs in closed form."""
    z = ep.x.astype(np.float64)
    basis = np.stack([z, z ** 2, np.maximum(z - 1.0, 0.0), np.maximum(-z - 1.0, 0.0)], axis=-1)  # (N, 2D, B)
    sums = np.zeros((ep.n_episodes, *basis.shape[1:]))
    np.add.at(sums, ep.episode, basis)
    return sums / ep.length[:, None, None]


RIDGE = np.logspace(-4, 3, 15)  # the ridge penalties generalised cross-validation chooses from


def _standardised(Phi_train: np.ndarray, Phi_test: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mu, sd = Phi_train.mean(0), Phi_train.std(0)
    sd = np.where(sd > 1e-12, sd, 1.0)
    return (Phi_train - mu) / sd, (Phi_test - mu) / sd


def gcv_penalty(Phi: np.ndarray, y: np.ndarray) -> float:
    """The ridge penalty generalised cross-validation chooses for y on [1, Phi] (Phi standardised)."""
    n = len(y)
    A, _ = _standardised(Phi, Phi[:0])
    U, S, _ = np.linalg.svd(A, full_matrices=False)
    yc = y - y.mean()
    Uy = U.T @ yc
    best, best_lam = math.inf, RIDGE[-1] * n
    for lam in RIDGE * max(n, 1):
        f = S ** 2 / (S ** 2 + lam)
        resid = yc - U @ (f * Uy)
        gcv = float(resid @ resid) / max((n - 1 - f.sum()) ** 2, 1e-12)
        if gcv < best:
            best, best_lam = gcv, lam
    return best_lam


def ridge_fit_predict(Phi_train: np.ndarray, y_train: np.ndarray, Phi_test: np.ndarray, lam: float) -> np.ndarray:
    """Ridge regression of y on [1, Phi] at penalty ``lam`` (columns standardised on the training
    rows, the intercept unpenalised); the test rows' predictions."""
    if Phi_train.shape[1] == 0:
        return np.full(len(Phi_test), y_train.mean())
    A, B = _standardised(Phi_train, Phi_test)
    yc = y_train - y_train.mean()
    coef = np.linalg.solve(A.T @ A + lam * np.eye(A.shape[1]), A.T @ yc)
    return y_train.mean() + B @ coef


@dataclass
class EvidenceSettings:
    splits: int = 10   # random halvings of the episodes: fit on one half, test on the other
    alpha: float = 0.05
    q: float = 0.1
    min_episodes: int = 20


def half_of(index: np.ndarray, split: int) -> np.ndarray:
    """The half (0: fit, 1: test) of each buffer episode in a split, fixed by its index (Knuth's
    multiplicative hash), so an episode is on the same side of a split at every evaluation."""
    h = (np.asarray(index, np.uint64) * np.uint64(2654435761) + np.uint64(split * 40503 + 1)) % np.uint64(2 ** 32)
    return ((h * np.uint64(2246822519)) % np.uint64(2 ** 32) >> np.uint64(16)).astype(np.int64) % 2


class Splits:
    """Return models fitted on one half of the episodes and scored on the other, for several
    random halvings. Given the fitted model, a test on the other half is exact (Lei et al.'s split
    LOCO); over the halvings, p-values are aggregated by twice their median, which stays valid
    however the halvings depend on each other (Meinshausen, Meier and Buehlmann 2009). Cross-fitting,
    which pools every fold's held-out scores, is not: for an edge of no effect the folds' models
    share most of their data, so their scores are strongly correlated and a pooled test rejects
    too often (docs/design.md)."""

    def __init__(self, ep: Episodes, settings: EvidenceSettings):
        self.s, self.ep = settings, ep
        self.phi = episode_features(ep)  # (E, 2D, B)
        self.halves = [half_of(ep.index, k) for k in range(settings.splits)]
        self.halves = [h for h in self.halves if (h == 0).sum() >= 3 and (h == 1).sum() >= 6]
        every = self.phi[:, :ep.n_real, :].reshape(ep.n_episodes, -1)
        # one penalty per split, chosen on every real input, for every set of inputs: models that
        # differ by an edge then differ only by it
        self.penalty = [gcv_penalty(every[h == 0], ep.y[h == 0]) for h in self.halves]
        self._cache: dict[frozenset, list[np.ndarray]] = {}

    def forecast(self, members: frozenset) -> list[np.ndarray]:
        """Per split, the test half's predictions of y from the inputs in ``members``."""
        if members not in self._cache:
            cols = self.phi[:, sorted(members), :].reshape(self.ep.n_episodes, -1)
            self._cache[members] = [ridge_fit_predict(cols[h == 0], self.ep.y[h == 0], cols[h == 1], lam)
                                    for h, lam in zip(self.halves, self.penalty)]
        return self._cache[members]

    def p(self, full: frozenset, restricted: frozenset) -> float:
        """Twice the median over the splits of the encompassing test's p on the test half."""
        F, P = self.forecast(full), self.forecast(restricted)
        ps = [encompassing_p(self.ep.y[h == 1], p_, f_)[1] for h, f_, p_ in zip(self.halves, F, P)]
        return min(1.0, 2.0 * float(np.median(ps))) if ps else 1.0

    def effect(self, full: frozenset, restricted: frozenset, rng: np.random.Generator,
               draws: int = 1000) -> tuple[float, float, float]:
        """The share the edge explains on the test halves (their mean over the splits), and a 90%
        interval from resampling episodes within each split, pooled."""
        F, P = self.forecast(full), self.forecast(restricted)
        per = max(draws // max(len(self.halves), 1), 50)
        ests, boots = [], []
        for h, f_, p_ in zip(self.halves, F, P):
            est, boot = share_draws(self.ep.y[h == 1], p_, f_, rng, per)
            ests.append(est), boots.append(boot)
        if not ests:
            return math.nan, math.nan, math.nan
        pooled = np.concatenate(boots) - np.repeat(np.array(ests) - np.mean(ests), per)
        lo, hi = np.quantile(pooled, [0.05, 0.95])
        return float(np.mean(ests)), float(lo), float(hi)

    def unexplained(self, members: frozenset) -> float:
        """The held-out mean squared error of the set's forecasts, recalibrated, over Var(y)."""
        out = [np.mean(calibrated_errors(self.ep.y[h == 1], f_) ** 2) / max(np.var(self.ep.y[h == 1]), 1e-300)
               for h, f_ in zip(self.halves, self.forecast(members))]
        return float(np.mean(out)) if out else math.nan

    @property
    def n_test(self) -> float:
        return float(np.mean([(h == 1).sum() for h in self.halves])) if self.halves else 0.0


# ---------------------------------------------------------------------------- the decision
@dataclass
class EdgeEvidence:
    kind: str        # "state" or "action"
    index: int
    label: str
    state: str       # one of STATES
    effect: float    # share of the held-out returns' variance the edge alone explains
    low: float       # its 90% interval
    high: float
    p: float         # one-sided p of the encompassing test against the final set
    group: str = ""        # the id of the group it was tested in ("" where none), shared by its members
    group_state: str = ""  # that group's state ("" where none)


@dataclass
class GroupEvidence:
    """Inputs tested together: members the data cannot tell apart, tested as one."""

    id: str              # shared by its members' EdgeEvidence.group
    members: list[str]   # their labels
    state: str           # "confirmed", or the state it would have as an edge
    effect: float        # the share of the returns' variance the group's own variation explains
    low: float
    high: float
    p: float

    def line(self) -> str:
        return (f"group {self.id} ({', '.join(self.members)}), tested together: {self.state}, effect "
                f"{self.effect:.2e} [{self.low:.2e}, {self.high:.2e}], p {self.p:.2g}")


@dataclass
class Evidence:
    step: int
    episodes: int
    floor: float                 # the smallest share this run detects 4 times in 5
    unexplained: float           # the final set's held-out MSE / Var(y)
    edges: list[EdgeEvidence]    # every state dim, then every action
    placebo_p: list[float]       # the placebos' p-values (calibration)
    groups: list[GroupEvidence] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    # what the episodes are: "buffer" (the run's replay buffer, what it trained on) or "collected"
    # (episodes of the checkpoint's stochastic policy, for a checkpoint whose buffer is gone)
    source: str = "buffer"

    def states(self, kind: str) -> list[str]:
        return [e.state for e in self.edges if e.kind == kind]

    def decided(self, kind: str) -> np.ndarray:
        """The set the evidence decides, as a 0/1 mask over the state dims or the actions."""
        return np.array([e.state in ("confirmed", "in a confirmed group") for e in self.edges if e.kind == kind],
                        np.float32)

    def placebo_rate(self, alpha: float = 0.05) -> float:
        return float(np.mean(np.array(self.placebo_p) < alpha)) if self.placebo_p else math.nan

    def group_lines(self) -> list[str]:
        """One line per group tested."""
        return [g.line() for g in self.groups]

    def calibration_note(self) -> str:
        """What the placebos say of the test on this run, in one sentence."""
        below = sum(p < 0.05 for p in self.placebo_p)
        return f"Placebos (inputs taken from other episodes) below p 0.05: {below} of {len(self.placebo_p)}."

    def to_payload(self) -> dict[str, Any]:
        return {"step": self.step, "episodes": self.episodes, "floor": self.floor, "unexplained": self.unexplained,
                "edges": [vars(e).copy() for e in self.edges], "placebo_p": list(self.placebo_p),
                "groups": [vars(g).copy() for g in self.groups], "settings": dict(self.settings),
                "source": self.source}

    @classmethod
    def from_payload(cls, d: dict[str, Any]) -> Evidence:
        """The stored evidence; UnknownState names a state or source this version does not know."""
        for e in d["edges"]:
            if e["state"] not in STATES:
                raise UnknownState(f"edge {e.get('label')!r} has the state {e['state']!r}, not one of "
                                   f"{', '.join(STATES)}")
        if d.get("source", "buffer") not in SOURCES:
            raise UnknownState(f"the source {d['source']!r} is not one of {', '.join(SOURCES)}")
        edges = [_edge(e) for e in d["edges"]]
        if "groups" in d:
            groups = [GroupEvidence(**g) for g in d["groups"]]
        else:  # stored with one group, the actions not confirmed alone
            members = [e.label for e in edges if e.group == "actions"]
            eff = d.get("group_effect", (math.nan,) * 3)
            p = d.get("group_p", math.nan)
            groups = [GroupEvidence("actions", members, "confirmed" if p < 0.05 else "undecided", *eff, p)] \
                if p == p else []
        return cls(d["step"], d["episodes"], d["floor"], d["unexplained"], edges, list(d["placebo_p"]), groups,
                   dict(d.get("settings", {})), d.get("source", "buffer"))


def _edge(d: dict[str, Any]) -> EdgeEvidence:
    """A stored edge; one stored with a group flag (the actions, confirmed together) gets its group."""
    d = {k: v for k, v in d.items() if k != "kept"}
    if isinstance(d.get("group"), bool):
        grouped = d.pop("group")
        if grouped:
            d.update(state="in a confirmed group", group="actions", group_state="confirmed")
    return EdgeEvidence(**d)


def take(buffer, labels: tuple[list[str], list[str]], step: int, seed: int,
         settings: EvidenceSettings | None = None) -> Evidence | None:
    """Evidence on the buffer's finished episodes (None with fewer than ``min_episodes``)."""
    settings = settings or EvidenceSettings()
    if buffer.n_complete < max(settings.min_episodes, 12):
        return None
    ep = episodes_of(buffer, seed)
    return decide(Splits(ep, settings), labels, step, np.random.default_rng([seed, step, 29]))


def decide(splits: Splits, labels: tuple[list[str], list[str]], step: int, rng: np.random.Generator) -> Evidence:
    s, ep = splits.s, splits.ep
    D = ep.n_real
    obs_labels, act_labels = labels
    d_s = len(obs_labels)

    def test(full: set, restricted: set) -> tuple[float, tuple[float, float, float]]:
        full, restricted = frozenset(full), frozenset(restricted)
        return splits.p(full, restricted), splits.effect(full, restricted, rng)

    kept = set(range(D))
    while kept:  # backward elimination: drop the least significant edge while one is not significant
        order = sorted(kept)
        ps = [splits.p(frozenset(kept), frozenset(kept - {i})) for i in order]
        worst = int(np.argmax(ps))
        if ps[worst] < s.alpha:
            break
        kept.discard(order[worst])
    # every input against the final set: kept ones by removal, dropped ones (and the placebos) by addition
    results = [test(kept, kept - {i}) if i in kept else test(kept | {i}, kept) for i in range(2 * D)]
    unexplained = splits.unexplained(frozenset(kept))
    # the share a test at alpha / 2 (twice the median p) on the test halves detects 4 times in 5
    floor = (_norm_ppf(1 - s.alpha / 2) + Z_POWER) ** 2 * unexplained / max(splits.n_test, 1.0)
    real_p = np.array([results[j][0] for j in range(D)])
    # BH at q = 0.1 can pass a p above alpha when many edges are significant: a confirmed edge is
    # also significant on its own, so confirmed is always a subset of p < alpha
    confirmed = benjamini_hochberg(real_p, s.q) & (real_p < s.alpha)
    edges = []
    for i in range(D):
        p, (eff, lo, hi) = results[i]
        state = "confirmed" if confirmed[i] else "supported" if p < s.alpha else \
            "negligible" if hi < floor else "undecided"
        kind, idx = ("state", i) if i < d_s else ("action", i - d_s)
        label = obs_labels[idx] if kind == "state" else act_labels[idx]
        edges.append(EdgeEvidence(kind, idx, label, state, eff, lo, hi, p))
    # the actions not confirmed alone, together: a group of weak costs
    rest = [i for i in range(d_s, D) if edges[i].state != "confirmed"]
    group_p, group_effect = math.nan, (math.nan, math.nan, math.nan)
    if len(rest) > 1:
        group_p, group_effect = test(kept | set(rest), kept - set(rest))
        for i in rest:
            edges[i].group, edges[i].group_state = "actions", "confirmed" if group_p < s.alpha else "undecided"
            if group_p < s.alpha:
                edges[i].state = "in a confirmed group"
    placebo_p = [results[D + j][0] for j in range(D)]
    groups = [GroupEvidence("actions", [edges[i].label for i in rest],
                            "confirmed" if group_p < s.alpha else "undecided",
                            *(float(v) for v in group_effect), float(group_p))] if rest else []
    return Evidence(step, ep.n_episodes, float(floor), unexplained, edges, placebo_p, groups,
                    {k: getattr(s, k) for k in ("splits", "alpha", "q")})
