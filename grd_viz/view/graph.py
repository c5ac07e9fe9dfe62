"""The learned causal graph as data: a time-unrolled networkx DAG, its summary graph, exports.

Node ids: ``s{i}@{t}``, ``a{k}@{t}``, ``r@{t}`` for each time slice t, and ``R`` (the return).
Graph attributes: ``slices``, ``threshold`` and ``evidence`` ("calibrated" or "not calibrated",
whether the evidence of the reward edges is calibrated on this run; "" without evidence).
Node attributes: ``label`` ("rootx velocity"), ``kind`` (state / action / reward / return),
``index``, ``slice``, ``compact`` (in c^{s->pi}), ``reward_parent``.
Edge attributes: ``prob`` (P(edge), a training quantity), ``kept`` (the greedy mask keeps it),
``mask`` (s2r, a2r, s2s, a2s, or "sum" for r@t -> R), ``lag`` (1 across slices, 0 within one); and
on a reward edge (s2r, a2r) of a checkpoint with evidence, its row's attributes
(:meth:`grd_viz.learn.edges.RewardEdge.attributes`): ``evidence`` (its state), ``effect``,
``effect_low``, ``effect_high`` (the share of the returns' variance it explains and its 95%
interval), ``p``, ``group`` (the id of the group it was tested in, empty where none) and
``group_evidence`` (that group's state).

An edge is drawn when the greedy mask keeps it (``threshold=None``, the default) or when
P(edge) >= ``threshold``; a reward edge the evidence finds (``RewardEdge.found``) is drawn too,
even where the mask dropped it. No plotting here: figures live in :mod:`grd_viz.view.figures`.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import numpy as np

from grd_viz.errors import GrdVizError
from grd_viz.model.causal import MASK_NAMES, greedy_of_probs, kept


@dataclass
class MaskSet:
    """Edge probabilities and greedy masks of the four masks, with the labels of their dims, and
    the reward edges as their one owner gives them (:mod:`grd_viz.learn.edges`), where known."""

    probs: dict[str, np.ndarray]
    greedy: dict[str, np.ndarray]
    obs_labels: list[str]
    act_labels: list[str]
    compact: np.ndarray | None = None
    rewards: list | None = None  # RewardEdge rows, state dims then actions (None: masks given as arrays)
    calibrated: bool | None = None  # whether the evidence is calibrated on this run (None: no evidence)

    @classmethod
    def from_checkpoint(cls, ckpt, history_index: int | None = None) -> MaskSet:
        """The masks of a loaded checkpoint; ``history_index`` picks an evaluation from its history
        instead: its P(edge), its greedy masks and the policy mask of that moment (a checkpoint
        written before the history kept greedy masks gives the greedy masks of P(edge))."""
        if ckpt.masks is None:
            raise GrdVizError(f"{ckpt.path}: method {ckpt.method!r} learns no causal masks; there is no graph to draw")
        if history_index is None:
            probs = {k: ckpt.masks["probs"][k].numpy() for k in MASK_NAMES}
            greedy = {k: ckpt.masks["greedy"][k].numpy() for k in MASK_NAMES}
            compact = ckpt.masks["compact"]
            compact = None if compact is None else compact.numpy()
        else:
            h = ckpt.history
            probs = {k: h.probs[k][history_index].float().numpy() for k in MASK_NAMES}
            if all(k in h.greedy for k in MASK_NAMES):
                greedy = {k: h.greedy[k][history_index].float().numpy() for k in MASK_NAMES}
            else:
                greedy = {k: greedy_of_probs(v) for k, v in probs.items()}
            compact = h.compact[history_index].float().numpy() if h.compact is not None else None
        ms = cls.from_arrays(probs, greedy, ckpt.obs_labels, ckpt.act_labels, compact,
                             horizon=ckpt.config.policy_horizon)
        ms.rewards = ckpt.reward_edges(history_index)
        if history_index is None and ckpt.evidence is not None:
            ms.calibrated = ckpt.evidence.calibrated
        return ms

    @classmethod
    def from_arrays(cls, probs, greedy=None, obs_labels=None, act_labels=None, compact=None,
                    horizon: int = 1) -> MaskSet:
        probs = {k: np.asarray(probs[k], dtype=np.float64) for k in MASK_NAMES}
        greedy = ({k: greedy_of_probs(v) for k, v in probs.items()} if greedy is None
                  else {k: np.asarray(greedy[k], dtype=np.float32) for k in MASK_NAMES})
        ds, da = probs["s2r"].shape[0], probs["a2r"].shape[0]
        want = {"s2r": (ds,), "a2r": (da,), "s2s": (ds, ds), "a2s": (da, ds)}
        for k in MASK_NAMES:
            if probs[k].shape != want[k] or greedy[k].shape != want[k]:
                raise GrdVizError(f"mask {k} has shape {probs[k].shape}, expected {want[k]}")
        obs_labels = list(obs_labels) if obs_labels is not None else [f"s{i}" for i in range(ds)]
        act_labels = list(act_labels) if act_labels is not None else [f"a{k}" for k in range(da)]
        if compact is None:
            import torch

            from grd_viz.model.causal import compact_state

            compact = compact_state(torch.as_tensor(greedy["s2r"]), torch.as_tensor(greedy["s2s"]), horizon).numpy()
        return cls(probs, greedy, obs_labels, act_labels, np.asarray(compact, dtype=np.float32))

    @property
    def obs_dim(self) -> int:
        return len(self.obs_labels)

    @property
    def act_dim(self) -> int:
        return len(self.act_labels)

    def kept(self, name: str) -> np.ndarray:
        """Which edges of mask ``name`` the greedy mask keeps."""
        return kept(self.greedy[name])

    def reward_rows(self, name: str) -> list | None:
        """The reward edges of mask ``name`` (s2r or a2r), or None."""
        if self.rewards is None or name not in ("s2r", "a2r"):
            return None
        return [e for e in self.rewards if e.mask == name]

    def included(self, name: str, threshold: float | None) -> np.ndarray:
        """Boolean array: which edges of mask ``name`` are drawn (a reward edge the evidence finds
        always is: RewardEdge.found)."""
        out = self.kept(name) if threshold is None else self.probs[name] >= threshold
        rows = self.reward_rows(name)
        if rows is not None:
            out = out | np.array([e.found for e in rows], bool)
        return out

    def edge_evidence(self, name: str, idx: tuple[int, ...]) -> dict:
        """The evidence attributes of a reward edge (empty for a dynamics edge or without evidence)."""
        rows = self.reward_rows(name)
        return {} if rows is None else rows[idx[0]].attributes()


def _calibration(ms: MaskSet) -> str:
    """The graph's ``evidence`` attribute: whether its reward edges' evidence is calibrated on
    the run ("calibrated", "not calibrated"; "" without evidence)."""
    return "" if ms.calibrated is None else "calibrated" if ms.calibrated else "not calibrated"


#: More time slices than anyone reads (a lag of 32 steps); past it the drawing only grows.
MAX_SLICES = 32


def _check(threshold: float | None, slices: int, masks: Iterable[str]) -> tuple[str, ...]:
    if threshold is not None and not 0.0 <= threshold <= 1.0:
        raise GrdVizError(f"threshold must be in [0, 1] (got {threshold})")
    if not 1 <= slices <= MAX_SLICES:
        raise GrdVizError(f"the number of time slices K must be in 1..{MAX_SLICES} (got {slices})")
    masks = tuple(masks)
    bad = [m for m in masks if m not in MASK_NAMES]
    if bad:
        raise GrdVizError(f"unknown mask(s) {bad}; choose from {', '.join(MASK_NAMES)}")
    return masks


def _included(inc: dict[str, np.ndarray], masks) -> list[tuple[str, tuple[int, ...]]]:
    """(mask, index) of every drawn edge of the chosen masks, in the fixed order s2r, a2r, s2s, a2s."""
    return [(name, tuple(int(x) for x in idx)) for name in MASK_NAMES if name in masks
            for idx in zip(*np.nonzero(inc[name]))]


def _edge_adder(g: nx.DiGraph, ms: MaskSet):
    """add(u, v, mask name, index, lag): an edge carrying its P(edge) and greedy-mask value."""
    def add(u, v, name, idx, lag):
        g.add_edge(u, v, prob=float(ms.probs[name][idx]), kept=bool(ms.kept(name)[idx]), mask=name, lag=lag,
                   **ms.edge_evidence(name, idx))
    return add


def unrolled_graph(ms: MaskSet, slices: int = 2, threshold: float | None = None, hide_unused: bool = False,
                   include_return: bool = False, masks: Iterable[str] = MASK_NAMES) -> nx.DiGraph:
    """The time-unrolled DAG over ``slices`` time slices."""
    masks = _check(threshold, slices, masks)
    g = nx.DiGraph(slices=slices, threshold=-1.0 if threshold is None else float(threshold), evidence=_calibration(ms))
    s_par, a_par = ms.included("s2r", threshold), ms.included("a2r", threshold)  # as the edges are drawn
    for t in range(slices):
        for i, label in enumerate(ms.obs_labels):
            g.add_node(f"s{i}@{t}", label=label, kind="state", index=i, slice=t,
                       compact=bool(kept(ms.compact)[i]), reward_parent=bool(s_par[i]))
        for k, label in enumerate(ms.act_labels):
            g.add_node(f"a{k}@{t}", label=label, kind="action", index=k, slice=t, compact=False,
                       reward_parent=bool(a_par[k]))
        g.add_node(f"r@{t}", label="r_t" if t == 0 else f"r_t+{t}", kind="reward", index=0, slice=t, compact=False,
                   reward_parent=False)

    edge = _edge_adder(g, ms)
    inc = {name: ms.included(name, threshold) for name in MASK_NAMES}
    for t in range(slices):
        for name, idx in _included(inc, masks):
            if name in ("s2r", "a2r"):
                edge(f"{name[0]}{idx[0]}@{t}", f"r@{t}", name, idx, 0)
            elif t + 1 < slices:
                edge(f"{name[0]}{idx[0]}@{t}", f"s{idx[1]}@{t + 1}", name, idx, 1)
    if include_return:
        g.add_node("R", label="return", kind="return", index=0, slice=slices - 1, compact=False, reward_parent=False)
        for t in range(slices):
            g.add_edge(f"r@{t}", "R", prob=1.0, kept=True, mask="sum", lag=0)
    if hide_unused:
        _hide_unused(g)
    return g


#: The reward view draws at most this many edges unless asked for more (the strongest first).
MAX_DRAWN_EDGES = 100


def reward_graph(ms: MaskSet, slices: int = 2, threshold: float | None = None, include_return: bool = False,
                 max_edges: int = MAX_DRAWN_EDGES) -> nx.DiGraph:
    """The readable default: the reward at every slice with its parents, and of the dynamics only
    the edges that lead to a reward parent within the ``slices`` drawn (the reward's ancestors),
    every dimension without a drawn edge hidden. Beyond ``max_edges`` the weakest dynamics edges
    go (the reward's own edges always stay); ``g.graph["dropped"]`` says how many."""
    full = unrolled_graph(ms, slices, threshold, False, include_return)
    keep = set()
    relevant = {n for n, d in full.nodes(data=True) if d["kind"] == "reward"}
    for t in range(slices - 1, -1, -1):  # walk back: a node matters if an edge leads it to a relevant node
        for u, v, _d in full.edges(data=True):
            if v in relevant and full.nodes[u]["slice"] == t:
                keep.add((u, v))
        relevant |= {u for u, v in keep}
    if include_return:
        keep |= {(u, v) for u, v in full.edges if v == "R"}
    into_reward = [e for e in keep if full.nodes[e[1]]["kind"] in ("reward", "return")]
    dynamics = sorted((e for e in keep if e not in into_reward), key=lambda e: -full.edges[e]["prob"])
    room = max(0, max_edges - len(into_reward))
    chosen = set(into_reward) | set(dynamics[:room])
    g = full.edge_subgraph(chosen).copy()
    g.add_nodes_from((n, d) for n, d in full.nodes(data=True) if d["kind"] in ("reward", "return"))
    g.graph.update(full.graph, view="reward", dropped=len(dynamics) - min(room, len(dynamics)), max_edges=max_edges)
    return g


def _hide_unused(g: nx.DiGraph) -> None:
    """Drop every state / action dimension (all its slices) that has no drawn edge anywhere."""
    used: set[tuple[str, int]] = set()
    for u, v in g.edges:
        for n in (u, v):
            d = g.nodes[n]
            if d["kind"] in ("state", "action"):
                used.add((d["kind"], d["index"]))
    drop = [n for n,
            d in g.nodes(data=True) if d["kind"] in ("state", "action") and (d["kind"], d["index"]) not in used]
    g.remove_nodes_from(drop)


def summary_graph(ms: MaskSet, threshold: float | None = None, hide_unused: bool = False,
                  masks: Iterable[str] = MASK_NAMES) -> nx.DiGraph:
    """The rolled-up graph: one node per variable; ``lag`` 1 marks edges into the next step
    (self-loops are a dimension's own persistence), ``lag`` 0 the edges into r_t."""
    masks = _check(threshold, 1, masks)
    g = nx.DiGraph(threshold=-1.0 if threshold is None else float(threshold), evidence=_calibration(ms))
    s_par, a_par = ms.kept("s2r"), ms.kept("a2r")
    for i, label in enumerate(ms.obs_labels):
        g.add_node(f"s{i}", label=label, kind="state", index=i, slice=0, compact=bool(kept(ms.compact)[i]),
                   reward_parent=bool(s_par[i]))
    for k, label in enumerate(ms.act_labels):
        g.add_node(f"a{k}", label=label, kind="action", index=k, slice=0, compact=False, reward_parent=bool(a_par[k]))
    g.add_node("r", label="reward", kind="reward", index=0, slice=0, compact=False, reward_parent=False)
    inc = {name: ms.included(name, threshold) for name in MASK_NAMES}
    edge = _edge_adder(g, ms)
    for name, idx in _included(inc, masks):
        if name in ("s2r", "a2r"):
            edge(f"{name[0]}{idx[0]}", "r", name, idx, 0)
        else:
            edge(f"{name[0]}{idx[0]}", f"s{idx[1]}", name, idx, 1)
    if hide_unused:
        _hide_unused(g)
    return g


#: A summary graph folds every slice into one node per variable: fewer arcs read.
MAX_SUMMARY_EDGES = 40


def reward_summary(ms: MaskSet, threshold: float | None = None, max_edges: int = MAX_SUMMARY_EDGES) -> nx.DiGraph:
    """The summary graph of the reward view: the reward's parents, and the lag-1 edges (self-loops
    included) into them, the strongest first, at most ``max_edges``."""
    full = summary_graph(ms, threshold)
    parents = {u for u, v in full.edges if v == "r"}
    into_r = [(u, v) for u, v in full.edges if v == "r"]
    dyn = sorted(((u, v) for u, v in full.edges if v in parents), key=lambda e: -full.edges[e]["prob"])
    room = max(0, max_edges - len(into_r))
    g = full.edge_subgraph(into_r + dyn[:room]).copy()
    g.add_node("r", **full.nodes["r"])
    g.graph.update(full.graph, view="reward", dropped=len(dyn) - min(room, len(dyn)), max_edges=max_edges)
    return g


# ------------------------------------------------------------------------------------- diff
def graph_diff(a: MaskSet, b: MaskSet, min_change: float = 0.0) -> dict[str, list[dict]]:
    """Edges gained (kept in b, not a), lost (kept in a, not b), and probability changes, per mask."""
    if (a.obs_dim, a.act_dim) != (b.obs_dim, b.act_dim):
        raise GrdVizError(f"cannot compare graphs of different sizes ({a.obs_dim}/{a.act_dim} vs "
                          f"{b.obs_dim}/{b.act_dim})")
    out: dict[str, list[dict]] = {"gained": [], "lost": [], "changed": []}
    for name in MASK_NAMES:
        ka, kb = a.kept(name), b.kept(name)
        delta = b.probs[name] - a.probs[name]
        for idx in np.ndindex(ka.shape):
            rec = {"mask": name, "index": [int(i) for i in idx], "source": _source_label(a, name, idx),
                   "target": _target_label(a, name, idx), "prob_a": float(a.probs[name][idx]),
                   "prob_b": float(b.probs[name][idx]), "delta": float(delta[idx])}
            if kb[idx] and not ka[idx]:
                out["gained"].append(rec)
            elif ka[idx] and not kb[idx]:
                out["lost"].append(rec)
            if abs(delta[idx]) > min_change:
                out["changed"].append(rec)
    out["changed"].sort(key=lambda r: -abs(r["delta"]))
    return out


def _source_label(ms: MaskSet, name: str, idx) -> str:
    return ms.obs_labels[idx[0]] if name in ("s2r", "s2s") else ms.act_labels[idx[0]]


def _target_label(ms: MaskSet, name: str, idx) -> str:
    return "reward" if name in ("s2r", "a2r") else f"next {ms.obs_labels[idx[1]]}"


# ------------------------------------------------------------------------------------- exports
REWARD_X_OFFSET = 0.45  # the reward node's offset right of its slice's column
REWARD_DROP = 1.5  # and below the last row


def node_positions(g: nx.DiGraph) -> dict[str, tuple[float, float]]:
    """Column = time slice; rows in a fixed order: state dims, then actions, then the reward. Only
    the dims in the graph get a row (hidden ones leave no gap)."""
    rows = {kind: {i: r for r, i in enumerate(sorted({d["index"] for _, d in g.nodes(data=True) if d["kind"] == kind}))}
            for kind in ("state", "action")}
    n_states, n_actions = len(rows["state"]), len(rows["action"])
    pos = {}
    for n, d in g.nodes(data=True):
        t = d["slice"]
        if d["kind"] == "state":
            pos[n] = (float(t), -float(rows["state"][d["index"]]))
        elif d["kind"] == "action":
            pos[n] = (float(t), -float(n_states + 0.5 + rows["action"][d["index"]]))
        elif d["kind"] == "reward":  # below and right of its column: the edges into it fan out, not merge
            pos[n] = (t + REWARD_X_OFFSET, -float(n_states + n_actions + 0.5 + REWARD_DROP))
        else:  # the return, below the reward row so r@t -> R do not run through other r@t
            pos[n] = (t + 0.5, -float(n_states + n_actions + 2.5))
    return pos


def write_graphml(g: nx.DiGraph, path: str | Path) -> None:
    nx.write_graphml(g, path)


def read_graphml(path: str | Path) -> nx.DiGraph:
    return nx.read_graphml(path)


def to_json(g: nx.DiGraph) -> str:
    return json.dumps(nx.node_link_data(g, edges="edges"), indent=1)


def from_json(text: str) -> nx.DiGraph:
    return nx.node_link_graph(json.loads(text), edges="edges")


def _dot_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    return '"' + str(v).replace("\\", "\\\\").replace('"', '\\"') + '"'


def to_dot(g: nx.DiGraph) -> str:
    """Graphviz DOT text carrying every node and edge attribute; states, actions and rewards get
    the shapes and slice ranks a reader expects."""
    shape = {"state": "ellipse", "action": "box", "reward": "diamond", "return": "doubleoctagon"}
    lines = ["digraph grd {", "  rankdir=LR;", '  node [fontname="Helvetica"];']
    for n, d in g.nodes(data=True):
        attrs = {**d, "shape": shape.get(d.get("kind"), "ellipse")}
        if d.get("kind") in ("state", "action"):
            attrs["label"] = f"{d['label']}\\nt={d['slice']}" if "@" in n else d["label"]
        body = ", ".join(f"{k}={_dot_value(v)}" for k, v in attrs.items())
        lines.append(f"  {_dot_value(n)} [{body}];")
    for u, v, d in g.edges(data=True):
        attrs = {**d, "penwidth": round(0.5 + 3 * d["prob"], 3), "style": "solid" if d["lag"] else "dashed"}
        body = ", ".join(f"{k}={_dot_value(x)}" for k, x in attrs.items())
        lines.append(f"  {_dot_value(u)} -> {_dot_value(v)} [{body}];")
    lines.append("}")
    return "\n".join(lines) + "\n"
