"""The statistics of the evidence (:mod:`grd_viz.learn.evidence`): a doubly robust test of "the
return does not depend on this input (or group of inputs) given all the others", with its effect
and interval from the same test.

Under the null, the return R (through y = standardised R/T) is independent of x_j's trajectory
given the other inputs' trajectories. Two models carry the test, and its validity rests on the
product of their errors (the Generalised Covariance Measure of Shah and Peters 2020, in the
partialling-out form of Chernozhukov et al. 2018):

- **the candidate's model** (:class:`grd_viz.learn.design.StepDesign`), fitted on every step of
  the buffer with no return involved: x_j's basis functions given every other input's step
  features (lags, moving averages in both directions, episode means, the episode's position in
  the buffer). Linear in those features, so an episode's mean residual is its mean features'
  residual: xi_e, one vector per episode.
- **the return model**, fitted on episodes: y on the episode means of the other inputs' basis
  functions, ridge at the penalty generalised cross-validation chooses, cross-fitted by folds of
  episodes; its residual eps_e.

The test (:func:`hotelling_test`) is the score test of eps on xi: Hotelling's T^2 of the mean
products eps_e xi_e with their uncentred covariance (their covariance under the null), in its F
form. The effect is the share of Var(y) that xi's own variation explains at the least-squares
coefficient, never below 0. Its 95% interval is the test inverted (Anderson and Rubin's
construction): every coefficient the same test does not reject at 0.05, mapped to its share, so
the interval's lower end is above 0 exactly when p < 0.05. :func:`projected_test` (the projected
covariance measure's scalar form) is the alternative ``bench/evidence.py`` measures beside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# ---------------------------------------------------------------------------- distributions


def t_sf(t: np.ndarray, df: float) -> np.ndarray:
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
        even = m * (b - m) * x / ((a + m2 - 1) * (a + m2))
        odd = -(a + m) * (a + b + m) * x / ((a + m2) * (a + m2 + 1))
        for num in (even, odd):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-12:
            break
    return h


def chi2_sf(x: float, k: int) -> float:
    """P(X > x) for a chi-square with ``k`` degrees of freedom (the regularized upper gamma)."""
    if x <= 0:
        return 1.0
    a, z = k / 2.0, x / 2.0
    if z < a + 1:  # series for the lower part
        term = total = 1.0 / a
        for n in range(1, 500):
            term *= z / (a + n)
            total += term
            if term < total * 1e-15:
                break
        return max(0.0, 1.0 - total * math.exp(-z + a * math.log(z) - math.lgamma(a)))
    tiny, b = 1e-300, z + 1 - a  # continued fraction for the upper part
    c, d = 1 / tiny, 1 / b
    h = d
    for n in range(1, 500):
        an = -n * (n - a)
        b += 2
        d = an * d + b
        d = 1 / (d if abs(d) > tiny else tiny)
        c = b + an / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        if abs(d * c - 1) < 1e-15:
            break
    return min(1.0, math.exp(-z + a * math.log(z) - math.lgamma(a)) * h)


def norm_ppf(p: float) -> float:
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


def t_ppf(p: float, df: float) -> float:
    """The quantile of Student's t (bisection on :func:`t_sf`)."""
    if p == 0.5:
        return 0.0
    if p < 0.5:
        return -t_ppf(1 - p, df)
    lo, hi = 0.0, 2.0
    while float(t_sf(np.array([hi]), df)[0]) > 1 - p:
        hi *= 2
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if float(t_sf(np.array([mid]), df)[0]) > 1 - p else (lo, mid)
    return (lo + hi) / 2


def folded_bounds(t: float, df: float, tail: float = 0.05) -> tuple[float, float]:
    """The bounds (lo, hi) of |mu| / se at one-sided level ``tail`` each, from an observed |t| of a
    location-shifted Student's t (T = mu / se + t_df): lo solves P(|mu + T| >= |t|) = tail (0 where
    the two-sided p is already at least ``tail``, so lo > 0 exactly when p < tail), hi solves
    P(|mu + T| <= |t|) = tail. Together a (1 - 2 tail) interval, inverted from the test itself."""
    c = abs(t)

    def above(mu: float) -> float:  # P(|mu + T| >= c)
        return float(t_sf(np.array([c - mu]), df)[0] + t_sf(np.array([c + mu]), df)[0])

    def solve(target: float) -> float:
        lo, hi = 0.0, c + 10.0
        while above(hi) < target:
            hi *= 2
        for _ in range(80):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if above(mid) < target else (lo, mid)
        return (lo + hi) / 2

    return (0.0 if above(0.0) >= tail else solve(tail)), solve(1.0 - tail)


def holm(p: np.ndarray, level: float) -> np.ndarray:
    """Which of the p-values Holm's step-down procedure rejects at familywise level ``level``: the
    chance that any rejected null is true is at most ``level``, whatever the tests' dependence."""
    p = np.asarray(p, np.float64)
    m = len(p)
    out = np.zeros(m, bool)
    for k, i in enumerate(np.argsort(p, kind="stable")):
        if not p[i] <= level / (m - k):
            break
        out[i] = True
    return out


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


# ---------------------------------------------------------------------------- the return models
RIDGE = np.logspace(-4, 3, 15)  # the ridge penalties (times the rows) generalised cross-validation chooses from


def standardise(train: np.ndarray, *others: np.ndarray) -> tuple[np.ndarray, ...]:
    mu, sd = train.mean(0), train.std(0)
    sd = np.where(sd > 1e-12, sd, 1.0)
    return ((train - mu) / sd, *[(o - mu) / sd for o in others], sd)


def gcv_penalty(A: np.ndarray, y: np.ndarray) -> float:
    """The ridge penalty generalised cross-validation chooses for y on [1, A] (A standardised)."""
    n = len(y)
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


def ridge(A: np.ndarray, y: np.ndarray, lam: float) -> np.ndarray:
    """Ridge coefficients of y (centred) on the standardised columns of A (in the dual form when
    the rows are fewer than the columns)."""
    n, p = A.shape
    if p == 0:
        return np.zeros(0)
    yc = y - y.mean()
    if n < p:
        return A.T @ np.linalg.solve(A @ A.T + lam * np.eye(n), yc)
    return np.linalg.solve(A.T @ A + lam * np.eye(p), A.T @ yc)


# ---------------------------------------------------------------------------- the test
@dataclass
class Tested:
    """One test: its estimate, standard error, t, p, and the effect with its interval."""

    theta: float
    se: float
    t: float
    p: float
    effect: float   # the share of Var(y) the candidate's own variation explains
    low: float      # its 95% interval: the same test inverted
    high: float
    variation: float  # mean(xi^2): how much of the candidate varies on its own, per episode


NOTHING = Tested(0.0, math.inf, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)


def projected_test(eps: np.ndarray, xi: np.ndarray, var_y: float, level: float = 0.95) -> Tested:
    """The test of theta = 0 in eps = theta xi + u, by its score: t(theta0) = sum xi (eps - theta0 xi)
    over its own standard error sqrt(sum xi^2 (eps - theta0 xi)^2) (HC1), on E - 1 degrees of
    freedom; p is its two-sided p at theta0 = 0 (the GCM's statistic). The interval of theta is every
    theta0 the same test does not reject at 1 - ``level`` (Anderson and Rubin's inversion), mapped to
    the share theta^2 mean(xi^2) / var_y: its lower end is above 0 exactly when p < 1 - level."""
    n = len(eps)
    sxx = float(xi @ xi)
    if n < 4 or sxx <= 1e-300 or not np.isfinite(sxx):
        return NOTHING
    a = float(xi @ eps)
    scale = n / (n - 1)
    c0, c1, c2 = (scale * float(np.sum(xi ** 2 * eps ** 2)), scale * float(np.sum(xi ** 3 * eps)),
                  scale * float(np.sum(xi ** 4)))
    if c0 <= 0 or not math.isfinite(c0):
        return NOTHING
    t = a / math.sqrt(c0)
    df = n - 1
    p = float(min(1.0, 2 * t_sf(np.array([abs(t)]), df)[0]))
    theta = a / sxx
    v = sxx / n
    k2 = t_ppf(0.5 + level / 2, df) ** 2
    # (a - theta0 sxx)^2 <= k2 (c0 - 2 c1 theta0 + c2 theta0^2): a quadratic in theta0
    qa, qb, qc = sxx ** 2 - k2 * c2, -2 * (a * sxx - k2 * c1), a ** 2 - k2 * c0
    disc = qb ** 2 - 4 * qa * qc
    if qa > 0 and disc >= 0:  # a bounded interval around theta
        r = math.sqrt(disc)
        lo_t, hi_t = (-qb - r) / (2 * qa), (-qb + r) / (2 * qa)
        lo = 0.0 if lo_t <= 0 <= hi_t else min(lo_t ** 2, hi_t ** 2)
        hi = max(lo_t ** 2, hi_t ** 2)
    else:  # the data do not bound theta (a few episodes carry all of xi): no upper end
        lo, hi = (0.0 if p >= 1 - level else theta ** 2 * 0.0), math.inf
    se = abs(theta / t) if t else math.inf
    return Tested(theta, se, t, p, theta ** 2 * v / var_y, lo * v / var_y, hi * v / var_y, v)


def f_sf(x: float, d1: float, d2: float) -> float:
    """P(F > x) for Fisher's F with (d1, d2) degrees of freedom."""
    if x <= 0:
        return 1.0
    return float(_betainc(d2 / 2.0, d1 / 2.0, np.array([d2 / (d2 + d1 * x)]))[0])


def ncf_cdf(x: float, d1: float, d2: float, lam: float) -> float:
    """P(F' <= x) for the noncentral F with (d1, d2) degrees of freedom and noncentrality ``lam``
    (a Poisson mixture of incomplete betas)."""
    if x <= 0:
        return 0.0
    y = d1 * x / (d1 * x + d2)
    half = lam / 2.0
    top = int(half + 12 * math.sqrt(half) + 30)
    total = 0.0
    for j in range(top):
        w = math.exp(-half + j * math.log(half) - math.lgamma(j + 1)) if half > 0 else (1.0 if j == 0 else 0.0)
        if w < 1e-14 and j > half:
            break
        total += w * float(_betainc(d1 / 2.0 + j, d2 / 2.0, np.array([y]))[0])
    return min(max(total, 0.0), 1.0)


def f_ppf(q: float, d1: float, d2: float) -> float:
    """The q quantile of Fisher's F (bisection on :func:`f_sf`)."""
    lo, hi = 0.0, 10.0
    while f_sf(hi, d1, d2) > 1 - q:
        hi *= 2
    for _ in range(80):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if f_sf(mid, d1, d2) > 1 - q else (lo, mid)
    return (lo + hi) / 2


def _score_f(eps: np.ndarray, xi: np.ndarray, theta: np.ndarray) -> float:
    """The score's F at theta: Hotelling's T^2 of the products xi (eps - xi theta), their
    uncentred covariance (as under the hypothesis theta), in F form on (k, n - k)."""
    n, k = xi.shape
    u = eps - xi @ theta
    r = xi * u[:, None]
    m = r.mean(0)
    cov = (r.T @ r) / n
    try:
        t2 = float(n * m @ np.linalg.solve(cov + 1e-12 * np.trace(cov) / k * np.eye(k) + 1e-300 * np.eye(k), m))
    except np.linalg.LinAlgError:
        return 0.0
    return t2 * (n - k) / (k * (n - 1))


def hotelling_test(eps: np.ndarray, xi: np.ndarray, var_y: float, level: float = 0.95,
                   interval: bool = True, rays: int = 24) -> Tested:
    """The test of "eps does not depend on xi" by its score: Hotelling's T^2 of the products
    eps xi_b of every basis function b, with their uncentred covariance (as under the null), in its
    F form on (k, n - k) degrees of freedom. The effect is the share of Var(y) that xi's own
    variation explains, theta' (xi'xi / n) theta / Var(y) at the least-squares theta, never below
    0; its interval is the least and largest share over every theta the same test does not reject
    at 1 - ``level`` (the test inverted, as Anderson and Rubin's), found along ``rays`` directions
    from theta: its lower end is above 0 exactly when p < 1 - ``level``. Where the data bound no
    upper end, it is 1: the residual's own variance is at most Var(y), so no share exceeds 1."""
    n, k = xi.shape
    if n <= k + 4:
        return NOTHING
    gram = xi.T @ xi / n
    try:
        theta = np.linalg.solve(gram + 1e-12 * np.trace(gram) / k * np.eye(k), xi.T @ eps / n)
    except np.linalg.LinAlgError:
        return NOTHING
    return _tested(lambda th: _score_f(eps, xi, th), theta, gram, xi, var_y, level, interval, rays)


def wald_test(eps: np.ndarray, xi: np.ndarray, var_y: float, level: float = 0.95,
              interval: bool = True, rays: int = 24) -> Tested:
    """The same regression of eps on xi tested by Wald's statistic: theta's HC3 sandwich
    covariance from the fitted residuals eps - xi theta (each scaled by 1 / (1 - its leverage)),
    Hotelling's T^2 of theta in its F form on (k, n - k). Under the null it is the score test's
    twin; under a strong effect its covariance is not inflated by the effect itself, which bounds
    the score test's T^2 near n over the kurtosis of xi. The interval is the same test inverted:
    the least and largest share over the ellipsoid of theta it does not reject."""
    n, k = xi.shape
    if n <= k + 4:
        return NOTHING
    gram = xi.T @ xi / n
    ridge = 1e-12 * np.trace(gram) / k * np.eye(k)
    try:
        inv = np.linalg.inv(gram + ridge)
    except np.linalg.LinAlgError:
        return NOTHING
    theta = inv @ (xi.T @ eps / n)
    lev = np.einsum("ij,jk,ik->i", xi, inv, xi) / n
    r = xi * ((eps - xi @ theta) / np.maximum(1.0 - lev, 1e-3))[:, None]
    cov = inv @ (r.T @ r / n) @ inv / n
    try:
        prec = np.linalg.inv(cov + 1e-12 * np.trace(cov) / k * np.eye(k) + 1e-300 * np.eye(k))
    except np.linalg.LinAlgError:
        return NOTHING

    def stat(th: np.ndarray) -> float:
        d = theta - th
        return float(d @ prec @ d) * (n - k) / (k * (n - 1))

    return _tested(stat, theta, gram, xi, var_y, level, interval, rays)


def _tested(stat, theta: np.ndarray, gram: np.ndarray, xi: np.ndarray, var_y: float, level: float,
            interval: bool, rays: int) -> Tested:
    """A test of theta = 0 by ``stat`` (its F on (k, n - k) at a hypothesised theta): p, the
    share at theta, and the share's interval as the same test inverted, within [0, 1] (the set
    can be unbounded with too little data; no share exceeds the whole)."""
    n, k = xi.shape
    d1, d2 = k, n - k
    f0 = stat(np.zeros(k))
    share = lambda th: float(th @ gram @ th) / var_y  # noqa: E731
    lo = hi = math.nan
    if interval:
        crit = f_ppf(level, d1, d2)
        lo, hi = _inverted(stat, theta, gram, crit, share, rays)
        hi = min(hi, 1.0)
        if f0 <= crit:
            lo = 0.0
    return Tested(math.nan, math.nan, math.sqrt(max(f0 * k * (n - 1) / (n - k), 0.0)), f_sf(f0, d1, d2),
                  min(share(theta), 1.0), lo, hi, float(np.mean(xi ** 2)))


def _inverted(stat, theta, gram, crit, share, rays: int) -> tuple[float, float]:
    """(least, largest) share on the boundary of {theta0: score F <= crit}, along rays from theta
    in gram's whitened coordinates (the largest is inf where a ray never leaves the set). The rays
    toward 0 and away from it are among them: the share falls along the first, so the least is
    never above the share at theta (which the set holds, its F being 0), whatever the rays miss."""
    k = len(theta)
    vals, vecs = np.linalg.eigh(gram)
    back = vecs / np.sqrt(np.maximum(vals, 1e-300))  # whitened -> theta
    if k == 1:
        dirs = np.array([[1.0], [-1.0]])
    elif k == 2:
        a = np.linspace(0, 2 * np.pi, rays, endpoint=False)
        dirs = np.stack([np.cos(a), np.sin(a)], 1)
    else:
        g = np.random.default_rng(k).normal(size=(rays, k))
        dirs = np.concatenate([g / np.linalg.norm(g, axis=1, keepdims=True), np.eye(k), -np.eye(k)])
    w = np.sqrt(np.maximum(vals, 0.0)) * (vecs.T @ theta)  # theta, whitened
    if k > 1 and np.linalg.norm(w) > 0:
        dirs = np.concatenate([dirs, [-w / np.linalg.norm(w), w / np.linalg.norm(w)]])
    scale = math.sqrt(max(share(theta), 1e-12) + 1e-6)
    lows, highs = [], []
    for d in dirs:
        step = back @ d
        r_hi = scale
        while stat(theta + r_hi * step) <= crit and r_hi <= 1e6 * scale:
            r_hi *= 2
        if r_hi > 1e6 * scale:  # this ray never leaves the set: no upper end; the others still bound the least
            highs.append(math.inf)
            continue
        r_lo = 0.0
        for _ in range(24):
            mid = (r_lo + r_hi) / 2
            r_lo, r_hi = (mid, r_hi) if stat(theta + mid * step) <= crit else (r_lo, mid)
        edge = share(theta + r_hi * step)
        lows.append(edge)
        highs.append(edge)
    return min(lows, default=0.0), max(highs)
