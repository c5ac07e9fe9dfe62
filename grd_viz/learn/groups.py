"""The groups of the evidence (:mod:`grd_viz.learn.evidence`): what the data cannot tell apart,
tested together.

A parent and its echo (or its child, or its own parent) are near-collinear at the episode level,
and no valid test confirms either alone. Every input is clustered by average linkage on how alike
its episodes are to another's; the clusters are then tested from the top down (hierarchical
testing, Meinshausen 2008), each by the caller's test, given every input outside it.
"""

from __future__ import annotations

import numpy as np

from grd_viz.learn import dml
from grd_viz.learn.design import Episodes, StepDesign


def hierarchy(design: StepDesign, ep: Episodes, alone: np.ndarray, alpha: float, run,
              ) -> tuple[list[list[int]], list[dml.Tested], np.ndarray, np.ndarray]:
    """Hierarchical testing of clusters (Meinshausen 2008): the inputs (states and actions alike:
    an action and the state it drives can hide each other) clustered by average linkage on how
    alike their episodes are (the correlation of their episode means, or how much of one's own
    variation the other hides); from the top, a cluster's members not confirmed alone are tested
    together, given everything else, at alpha times their share of the inputs, and a cluster's
    two halves only once it is confirmed. ``run(members)`` is the test of a set of inputs.
    Returns the clusters tested (as member lists), their tests, which passed, and which of those
    passed with no confirmed cluster below them (the groups an input is confirmed in)."""
    D = ep.n_inputs
    tree = _tree(design, ep, list(range(D)))
    tested, tests, passed, parent = [], [], [], []
    queue = [(list(range(D)), 0.0, -1)]  # (cluster, its tested ancestor's adjusted p, that ancestor)
    while queue:
        cluster, above, up = queue.pop(0)
        members = [j for j in cluster if not alone[j]]
        if len(members) >= 2 and members not in tested:
            t = run(members)
            p_adj = max(min(1.0, t.p * D / len(members)), above)
            tested.append(members), tests.append(t), passed.append(p_adj < alpha), parent.append(up)
            if p_adj >= alpha:
                continue
            above, up = p_adj, len(tested) - 1
        queue += [(child, above, up) for child in _children(cluster, tree)]
    passed = np.array(passed, bool)
    # a confirmed cluster with a confirmed descendant is explained by it: the groups an input is
    # confirmed in are the confirmed clusters none of whose descendants is
    minimal = passed & np.array([not any(passed[c] for c in range(len(tested)) if _descends(c, g, parent))
                                 for g in range(len(tested))], bool)
    return tested, tests, passed, minimal


def _descends(c: int, g: int, parent: list[int]) -> bool:
    while parent[c] >= 0:
        c = parent[c]
        if c == g:
            return True
    return False


def _children(cluster: list[int], tree: list) -> list[list[int]]:
    """The two halves a cluster splits into."""
    for members, halves in tree:
        if members == cluster and halves is not None:
            return [halves[0], halves[1]]
    return []


def _tree(design: StepDesign, ep: Episodes, inputs: list[int]) -> list:
    """Average-linkage agglomeration of ``inputs``: every cluster it forms, as (members, its two
    halves or None for a single input)."""
    if not inputs:
        return []
    sim = _similarity(design, ep, inputs)
    clusters = [[j] for j in inputs]
    out = [([j], None) for j in inputs]
    while len(clusters) > 1:
        best, pair = -1.0, None
        for a in range(len(clusters)):
            for b in range(a + 1, len(clusters)):
                link = float(np.mean(sim[np.ix_([inputs.index(j) for j in clusters[a]],
                                                [inputs.index(j) for j in clusters[b]])]))
                if link > best:
                    best, pair = link, (a, b)
        a, b = pair
        joined = sorted(clusters[a] + clusters[b])
        out.append((joined, (clusters[a], clusters[b])))
        clusters[a] = joined
        clusters.pop(b)
    return out


def _similarity(design: StepDesign, ep: Episodes, inputs: list[int]) -> np.ndarray:
    """How alike two inputs' episodes are: the larger of the correlation of their episode means
    and the share of one's own episode-level variation the other hides (its variance given every
    input but the two, against given every input but itself)."""
    n = len(inputs)
    means = design.M[:, [design.targets(j)[0] for j in inputs]]
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.abs(np.nan_to_num(np.corrcoef(means, rowvar=False))) if ep.n_episodes > 2 and n > 1 else np.eye(n)
    sim = np.atleast_2d(corr).copy()
    alone = {j: np.var(design.residuals(design.block(j), design.targets(j)[:1])) for j in inputs}
    for a in range(n):
        for b in range(a + 1, n):
            i, j = inputs[a], inputs[b]
            own = np.unique(np.concatenate([design.block(m) for m in sorted((i, j))]))
            both = np.var(design.residuals(own, np.array([design.targets(i)[0], design.targets(j)[0]])), axis=0)
            hide = max(1 - alone[i] / max(both[0], 1e-300), 1 - alone[j] / max(both[1], 1e-300), 0.0)
            sim[a, b] = sim[b, a] = max(sim[a, b], hide)
    return sim
