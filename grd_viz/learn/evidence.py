"""Evidence for every reward edge, decided on the buffer's episodes.

P(edge) is a training quantity: how far phi_cau's logits moved under L_rew's push and L_sp's pull.
It says nothing of whether the data could tell the edge apart. This module asks the data, for each
input of the reward (each state dim, each action): does the return depend on it, given every other
input's trajectory, and how much of the returns does its own variation explain?

- **One doubly robust test per input, against all the others** (:mod:`grd_viz.learn.dml`): the
  input's basis residuals given the other inputs, from a model fitted on every step of the buffer,
  against the return's residual given the other inputs, from a model fitted on episodes and
  cross-fitted by folds of episodes; a score test of the two. Its validity rests on the product of
  the two models' errors, and the step-level model has every step to learn from. No backward
  elimination: an input's proxy cannot stand in for it.
- **Groups for what the data cannot tell apart** (:mod:`grd_viz.learn.groups`): a parent and
  its echo (or its child, or its own parent) are near-collinear at the episode level, and no
  valid test confirms either alone. The inputs (states and actions alike) are clustered by
  average linkage on how alike their episodes are; from the top, a cluster's members not
  confirmed alone are tested together, given every other input, by the same test at alpha times
  their share of the inputs, and its halves only once it is confirmed (hierarchical testing,
  Meinshausen 2008). An edge not confirmed alone whose smallest confirmed cluster holds it is
  **in a confirmed group**, and the group is named.
- **Placebos that look like non-parents** (:mod:`grd_viz.learn.design`): shadows (an input's
  values from another episode) and structured placebos built from the run's own inputs (an echo,
  a nonlinear lead, a slow copy, each with noise from another episode), non-parents by
  construction with the within-episode dependence real non-parents have, through the same test.
  A run whose structured placebos pass p < alpha more often than 2 alpha is **not calibrated**,
  and says so wherever its evidence is shown.
- **The effect**: the share of the returns' variance the input's own variation explains, with a
  95% interval from the same test inverted (its lower end is above 0 exactly when p < 0.05).
  The run's **floor** is the share this run detects four times in five, from the full return
  model's cross-fitted error and the number of episodes.

Each edge gets one state (``STATE_WORDS``): confirmed, in a confirmed group, supported, undecided
or negligible. No state says an edge is absent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from grd_viz.learn import dml
from grd_viz.learn.design import KNOTS, STRUCTURED, Episodes, StepDesign, episodes_of, placebos
from grd_viz.learn.groups import hierarchy

#: The states of an edge, in the order of their codes in a run's history (a state is added at the end).
STATES = ("negligible", "undecided", "supported", "confirmed", "in a confirmed group")
#: What each state means, in words (every view explains the states with these).
STATE_WORDS = {
    "confirmed": "significant after Holm's correction at 0.1 over every reward edge (where the test holds its "
                 "level, at most one run in ten confirms any false edge), and at p < 0.05 on its own",
    "in a confirmed group": "not significant alone, but the group it was tested in is confirmed: the data cannot "
                            "tell its members apart",
    "supported": "p < 0.05 uncorrected",
    "undecided": "not significant, and its interval reaches the floor: an effect this run could see is still "
                 "possible (not significant is not absent)",
    "negligible": "not significant, and its interval lies below the floor: whether there or not, it explains less "
                  "than this run can see",
}
#: Where an evidence's episodes came from, in words.
SOURCES = {"buffer": "of the run's buffer", "collected": "collected by the checkpoint's own stochastic policy",
           "replayed": "that replay, open loop, the actions taken in other episodes by the checkpoint's own "
                       "stochastic policy"}
NO_EVIDENCE = -1  # the state code of an evaluation without evidence (too few episodes)
#: The test this version takes; evidence a checkpoint stores from another is set aside, not misread.
TEST = "score GCM, Holm, hierarchical groups"
POWER = 0.8  # the floor: the share detected this often


class UnknownState(ValueError):
    """Stored evidence in a state, from a source or of a test this version does not name."""


@dataclass
class EvidenceSettings:
    folds: int = 10      # the cross-fitting's folds of episodes
    alpha: float = 0.05
    familywise: float = 0.1  # Holm's level over the run's edges: the chance that any confirmed edge is false
    min_episodes: int = 20
    form: str = "score"  # the score's Hotelling T^2; "wald": the same regression by Wald's; "projected": the
    #                      projected covariance measure (bench/evidence.py measures them side by side)
    pairs: bool = True   # the return model reads the products of every two inputs too (interactions)
    drop: tuple = ()     # step features left out (experiments)
    more: tuple = ()     # further step feature families (grd_viz.learn.design.MORE)
    basis: int = 2       # the basis functions of each input the test reads (z, z^2; then z^3 with cube, the hinges)
    knots: tuple = KNOTS  # those of the inputs' hinges (grd_viz.learn.design.KNOTS)
    return_basis: int = 0  # the basis functions of each input the return model reads (0: all)
    mix: bool = False    # placebos that are a nonlinear function of two inputs (measured in bench/evidence.py dev)
    level: float = 0.95  # the intervals' level (bench/evidence.py measures the 0.9 intervals' coverage too)
    clip: bool = False   # the test reads z clipped at +-1 too, an odd saturating function (a tanh's shape)
    #                      (measured in bench/evidence.py dev)
    cube: bool = False   # z^3 is the third function of every input's basis, before the hinges: the test
    #                      reads it with basis 3, the step model and the return model as one more feature
    #                      (a polynomial's conditional mean under additive noise stays in the span of the
    #                      parent's polynomials, a hinge's does not; measured in bench/evidence.py dev)
    products: str = ""   # where the return model reads the products of two inputs, the test reads too
    #                      "all" the candidate's products with every other input, or "direction" their sum
    #                      weighted as the return model (fitted on the other folds) weighs them
    #                      (measured in bench/evidence.py dev)

    def __post_init__(self) -> None:
        """Readings that cannot be taken are refused here, before any work."""
        if self.clip and not (len(self.knots) and self.knots[0] > 0):
            raise ValueError("clip reads the hinges at the first knot, which must be above 0")
        if self.clip and self.cube:
            raise ValueError("clip reads the hinges as the third and fourth functions; cube puts z^3 there: "
                             "choose one")
        if self.products not in ("", "all", "direction"):
            raise ValueError(f"products {self.products!r}: choose '', 'all' or 'direction'")


@dataclass
class EdgeEvidence:
    kind: str        # "state" or "action"
    index: int
    label: str
    state: str       # one of STATES
    effect: float    # the share of the returns' variance the input's own variation explains
    low: float       # its 95% interval (the test inverted)
    high: float
    p: float         # two-sided p of its test against every other input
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
    unexplained: float           # the full return model's cross-fitted MSE / Var(y)
    edges: list[EdgeEvidence]    # every state dim, then every action
    placebo_p: dict[str, list[float]]  # per kind of placebo (design.PLACEBO_KINDS), their p-values
    groups: list[GroupEvidence] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    # what the episodes are: "buffer" (the run's replay buffer, what it trained on), "collected"
    # (episodes of the checkpoint's stochastic policy, acting on its state) or "replayed" (episodes
    # that play the actions that policy took in others: evaluation.ACTIONS)
    source: str = "buffer"

    def states(self, kind: str) -> list[str]:
        return [e.state for e in self.edges if e.kind == kind]

    def decided(self, kind: str) -> np.ndarray:
        """The set the evidence decides, as a 0/1 mask over the state dims or the actions: the
        edges confirmed alone or in a confirmed group."""
        return np.array([e.state in ("confirmed", "in a confirmed group") for e in self.edges if e.kind == kind],
                        np.float32)

    def placebo_rate(self, kinds: tuple[str, ...] = STRUCTURED) -> float:
        """The share of these kinds' placebos with p < alpha (NaN: none)."""
        ps = [p for k in kinds for p in self.placebo_p.get(k, [])]
        return float(np.mean(np.array(ps) < self.alpha)) if ps else math.nan

    @property
    def alpha(self) -> float:
        return float(self.settings.get("alpha", 0.05))

    @property
    def calibrated(self) -> bool:
        """The structured placebos pass p < alpha at most 2 alpha of the time."""
        rate = self.placebo_rate()
        return not (rate > 2 * self.alpha)

    def group_lines(self) -> list[str]:
        """One line per group tested."""
        return [g.line() for g in self.groups]

    def calibration_note(self) -> str:
        """What the placebos say of the test on this run, in one sentence."""
        def count(kinds):
            ps = [p for k in kinds for p in self.placebo_p.get(k, [])]
            return f"{sum(p < self.alpha for p in ps)} of {len(ps)}"

        verdict = ("calibrated" if self.calibrated else
                   f"NOT CALIBRATED: its structured placebos pass more often than {2 * self.alpha:g}, so its "
                   f"confirmed edges may hold non-parents")
        return (f"Placebos below p {self.alpha:g}: structured (echo, lead, slow copy of an input) {count(STRUCTURED)}, "
                f"shadows {count(('shadow',))}: {verdict}.")

    def floor_note(self) -> str:
        """One line where a confirmed edge explains less than the floor ('' where none does)."""
        below = [e.label for e in self.edges if e.state == "confirmed" and e.effect < self.floor]
        if not below:
            return ""
        return (f"Confirmed below the floor ({', '.join(below)}): found on this run, though a run of this size "
                f"detects a share that small less than 4 times in 5, so another may miss it.")

    def to_payload(self) -> dict[str, Any]:
        return {"step": self.step, "episodes": self.episodes, "floor": self.floor, "unexplained": self.unexplained,
                "edges": [vars(e).copy() for e in self.edges],
                "placebo_p": {k: list(v) for k, v in self.placebo_p.items()},
                "groups": [vars(g).copy() for g in self.groups], "settings": dict(self.settings),
                "source": self.source}

    @classmethod
    def from_payload(cls, d: dict[str, Any]) -> Evidence:
        """The stored evidence; UnknownState names a test, state or source this version does not know."""
        test = d.get("settings", {}).get("test") if isinstance(d.get("settings"), dict) else None
        if test != TEST:
            raise UnknownState(f"it was taken by another test ({test or 'an earlier one'}), not this version's")
        for e in d["edges"]:
            if e["state"] not in STATES:
                raise UnknownState(f"edge {e.get('label')!r} has the state {e['state']!r}, "
                                   f"not one of {', '.join(STATES)}")
        if d["source"] not in SOURCES:
            raise UnknownState(f"the source {d['source']!r} is not one of {', '.join(SOURCES)}")
        return cls(d["step"], d["episodes"], d["floor"], d["unexplained"], [EdgeEvidence(**e) for e in d["edges"]],
                   {k: list(v) for k, v in d["placebo_p"].items()}, [GroupEvidence(**g) for g in d["groups"]],
                   dict(d["settings"]), d["source"])


# ---------------------------------------------------------------------------- taking it
def take(buffer, labels: tuple[list[str], list[str]], step: int, seed: int,
         settings: EvidenceSettings | None = None) -> Evidence | None:
    """Evidence on the buffer's finished episodes (None with fewer than ``min_episodes``)."""
    settings = settings or EvidenceSettings()
    if buffer.n_complete < max(settings.min_episodes, 12):
        return None
    return decide(episodes_of(buffer), labels, step, settings, np.random.default_rng([seed, step, 29]))


def fold_of(index: np.ndarray, folds: int) -> np.ndarray:
    """The fold of each buffer episode: episodes in the order of a hash of their index (Knuth's
    multiplicative hash, so the folds mix early and late episodes the same way at every
    evaluation), dealt out in turn, so the folds differ in size by one at most."""
    h = (np.asarray(index, np.uint64) * np.uint64(2654435761)) % np.uint64(2 ** 32)
    out = np.empty(len(h), np.int64)
    out[np.argsort(h, kind="stable")] = np.arange(len(h)) % max(folds, 1)
    return out


class _ReturnModels:
    """Per fold of episodes: ridge regressions of y on the other folds' episode means of the
    inputs' bases, at the penalty generalised cross-validation chooses. Its form is the one of
    lowest cross-fitted error among: each input's first four basis functions (z, z^2, the hinges
    at +-1; five with ``cube``: z^3 before them) or its whole spline basis, each with or without
    (``pairs``) the products of every two inputs, which carry a reward's interactions. The richer
    forms pay where the episodes bear their columns and a reward needs them; with few episodes for
    many inputs they add only variance and cost power, and the error says which."""

    def __init__(self, ep: Episodes, design: StepDesign, folds: np.ndarray, pairs: bool = True, basis: int = 0):
        self.ep, self.folds, self.D = ep, folds, ep.n_inputs
        small = 4 + int(design.cube)  # z, z^2 (z^3) and the hinges at +-1
        sizes = [min(basis, design.nb)] if basis else sorted({min(small, design.nb), design.nb})
        every = [(i, j) for i in range(self.D) for j in range(i + 1, self.D)] if pairs else []
        products = None
        if every:
            a, b = np.array(every).T
            products = np.stack([np.mean(ep.z[s:s + n, a] * ep.z[s:s + n, b], axis=0)
                                 for s, n in zip(ep.start, ep.length)])
        best = None
        for nb in sizes:
            for with_pairs in ([False, True] if every else [False]):
                self.nb, self.pairs = nb, every if with_pairs else []
                blocks = [design.M[:, design.targets(j)[:nb]] for j in range(self.D)]
                self.Phi = np.concatenate(blocks + ([products] if with_pairs else []), 1)  # (E, nb D + pairs)
                self.lam = self._penalties()
                err = float(np.mean(self.fit([])[0] ** 2))
                if best is None or err < best[0]:
                    best = (err, nb, self.pairs, self.Phi, self.lam)
        _, self.nb, self.pairs, self.Phi, self.lam = best

    def _penalties(self) -> dict[int, float]:
        lam = {}
        for k in range(int(self.folds.max()) + 1):
            train = self.folds != k
            A, _sd = dml.standardise(self.Phi[train])
            lam[k] = dml.gcv_penalty(A, self.ep.y[train])
        return lam

    def cols(self, inputs) -> np.ndarray:
        """The columns of these inputs' bases and of the products of two of them."""
        inputs = set(inputs)
        base = [np.arange(j * self.nb, (j + 1) * self.nb) for j in sorted(inputs)]
        pair = [self.nb * self.D + n for n, (i, j) in enumerate(self.pairs) if i in inputs and j in inputs]
        return np.concatenate([*base, np.array(pair, np.int64)]).astype(np.int64) if inputs else np.zeros(0, np.int64)

    def fit(self, without: list[int], extra: np.ndarray | None = None, weigh: int = 0):
        """(eps, w): each episode's residual of y from the model of every input but ``without``
        (and ``extra`` columns, episode means of more bases), fitted on the other folds; and, when
        ``weigh`` columns at the end are asked for, their coefficients in raw units per episode's
        fold (a direction to project a residual on)."""
        keep = self.cols([j for j in range(self.D) if j not in without])
        X = self.Phi[:, keep] if extra is None else np.concatenate([self.Phi[:, keep], extra], 1)
        eps, w = np.zeros(self.ep.n_episodes), np.zeros((self.ep.n_episodes, weigh))
        for k, lam in self.lam.items():
            train, test = self.folds != k, self.folds == k
            A, B, sd = dml.standardise(X[train], X[test])
            coef = dml.ridge(A, self.ep.y[train], lam)
            eps[test] = self.ep.y[test] - self.ep.y[train].mean() - B @ coef
            if weigh:
                w[test] = (coef[-weigh:] / sd[-weigh:])[None, :]
        return eps, w


def decide(ep: Episodes, labels: tuple[list[str], list[str]], step: int, settings: EvidenceSettings,
           rng: np.random.Generator) -> Evidence:
    """Every input's test, the groups' and the placebos', and each edge's state."""
    s, D, E = settings, ep.n_inputs, ep.n_episodes
    obs_labels, act_labels = labels
    d_s = len(obs_labels)
    names = [*obs_labels, *act_labels]
    folds = fold_of(ep.index, max(2, min(s.folds, E // 3)))
    fake, kinds, _sources = placebos(ep, rng, folds, mix=s.mix)
    width = max(s.basis, 4) if s.clip else s.basis  # the placebos' basis functions built (clip reads the hinges)
    design = StepDesign(ep, folds, extra=fake, drop=s.drop, more=s.more, extra_basis=width, knots=s.knots,
                        cube=s.cube)
    returns = _ReturnModels(ep, design, folds, s.pairs, s.return_basis)
    products = s.products if returns.pairs and s.form != "projected" else ""
    if products and "pairs" not in s.more:  # the products at the step, as the test's targets
        design = StepDesign(ep, folds, extra=fake, drop=s.drop, more=s.more + ("pairs",), extra_basis=width,
                            knots=s.knots, cube=s.cube)
    var_y = float(np.var(ep.y)) or 1.0
    read = np.arange(min(s.basis, design.nb))

    def run(members: list[int]) -> dml.Tested:
        eps, _ = returns.fit(members)
        own = np.unique(np.concatenate([design.block(j) for j in members]))
        targets = np.concatenate([design.targets(j)[read] for j in members])
        if products == "all":
            targets = np.unique(np.concatenate([targets, *[design.block(j)[design.width:] for j in members]]))
        hinges = np.concatenate([design.targets(j)[2:4] for j in members]) if s.clip else targets[:0]
        xi = design.residuals(own, np.concatenate([targets, hinges]))
        if s.clip:  # clip(z, -1, 1) = z - max(z - 1, 0) + max(-z - 1, 0), less z: the hinges' difference
            xi, hinge = xi[:, :len(targets)], xi[:, len(targets):]
            xi = np.concatenate([xi, hinge[:, 0::2] - hinge[:, 1::2]], 1)
        if products == "direction":
            xi = np.concatenate([xi, _product_direction(design, returns, members, own)], 1)
        if s.form == "projected":
            _, w = returns.fit(members, returns.Phi[:, returns.cols(members)], weigh=returns.nb * len(members))
            keep = np.concatenate([j * returns.nb + read for j in range(len(members))])
            return dml.projected_test(eps, np.sum(xi * w[:, keep], 1), var_y, s.level)
        if s.form == "wald":
            return dml.wald_test(eps, _leading(xi, E), var_y, s.level)
        return dml.hotelling_test(eps, _leading(xi, E), var_y, s.level)

    tested = [run([j]) for j in range(D)]
    eps_all, _ = returns.fit([])
    unexplained = float(np.mean(eps_all ** 2)) / var_y
    floor = (dml.norm_ppf(1 - s.alpha / 2) + dml.norm_ppf(POWER)) ** 2 * unexplained / max(E, 1)
    p = np.array([t.p for t in tested])
    alone = dml.holm(p, s.familywise) & (p < s.alpha)
    edges = []
    for j, t in enumerate(tested):
        kind, idx = ("state", j) if j < d_s else ("action", j - d_s)
        edges.append(EdgeEvidence(kind, idx, names[j], _state(t, bool(alone[j]), s.alpha, floor),
                                  float(t.effect), float(t.low), float(t.high), float(t.p)))
    groups, group_tests, passed, minimal = hierarchy(design, ep, alone, s.alpha, run)
    found = []
    for g, (members, t) in enumerate(zip(groups, group_tests)):
        state = "confirmed" if passed[g] else _state(t, False, s.alpha, floor)
        found.append(GroupEvidence(f"g{g + 1}", [names[m] for m in members], state, float(t.effect), float(t.low),
                                   float(t.high), float(t.p)))
    for j in range(D):  # an input not confirmed alone: the confirmed group no smaller one explains
        holding = [g for g, members in enumerate(groups) if j in members and minimal[g] and not alone[j]]
        if holding:
            g = min(holding, key=lambda g: len(groups[g]))
            edges[j].group, edges[j].group_state, edges[j].state = found[g].id, "confirmed", "in a confirmed group"
    placebo_p = _placebos(design, returns, eps_all, fake, kinds, read, var_y, s.form, s.clip)
    return Evidence(step, E, float(floor), unexplained, edges, placebo_p, found,
                    {"folds": int(folds.max()) + 1, "alpha": s.alpha, "familywise": s.familywise, "form": s.form,
                     "pairs": bool(returns.pairs), "basis": int(returns.nb), "test": TEST,
                     **({"clip": True} if s.clip else {}),
                     **({"cube": True} if s.cube else {}), **({"products": products} if products else {})})


def _product_direction(design: StepDesign, returns: _ReturnModels, members: list[int], own: np.ndarray) -> np.ndarray:
    """(E, 1): the members' products with the other inputs, summed as the return model fitted on
    each episode's other folds weighs them, each episode's mean residual on the step design."""
    pairs = [n for n, (a, b) in enumerate(returns.pairs) if a in members or b in members]
    _, w = returns.fit(members, returns.Phi[:, returns.nb * returns.D + np.array(pairs, np.int64)], weigh=len(pairs))
    index = {pair: n for n, pair in enumerate(design.pairs)}
    targets = design.ep.n_inputs * design.width + np.array([index[returns.pairs[n]] for n in pairs], np.int64)
    return np.sum(design.residuals(own, targets) * w, 1, keepdims=True)


def _leading(xi: np.ndarray, episodes: int) -> np.ndarray:
    """A group's residuals on their leading directions, at most one per 8 episodes (a score test
    over more directions than the episodes bear has no power): the directions come from xi alone,
    which under the null is independent of the return's residual, so the test stays valid."""
    most = max(2, episodes // 8)
    if xi.shape[1] <= most:
        return xi
    _, _, vt = np.linalg.svd(xi, full_matrices=False)
    return xi @ vt[:most].T


def _state(t: dml.Tested, confirmed: bool, alpha: float, floor: float) -> str:
    if confirmed:
        return "confirmed"
    if t.p < alpha:
        return "supported"
    return "negligible" if t.high < floor else "undecided"


def _placebos(design: StepDesign, returns: _ReturnModels, eps_all: np.ndarray, fake: np.ndarray, kinds: list[str],
              read: np.ndarray, var_y: float, form: str, clip: bool = False) -> dict[str, list[float]]:
    """Every placebo through the same test, against every real input: its p-value, by kind."""
    m = fake.shape[1]
    b = design.extra_basis
    xi = design.residuals(np.zeros(0, np.int64), extra=np.arange(b * m)) if m else np.zeros((0, 0))
    out: dict[str, list[float]] = {}
    for i in range(m):
        x = xi[:, b * i + read]
        if clip:
            x = np.concatenate([x, xi[:, b * i + 2:b * i + 3] - xi[:, b * i + 3:b * i + 4]], 1)
        if form == "projected":
            _, w = returns.fit([], design.Mx[:, b * i + read], weigh=len(read))
            t = dml.projected_test(eps_all, np.sum(x * w, 1), var_y)
        elif form == "wald":
            t = dml.wald_test(eps_all, x, var_y, interval=False)
        else:
            t = dml.hotelling_test(eps_all, x, var_y, interval=False)
        out.setdefault(kinds[i], []).append(float(t.p))
    return out
