import json

import networkx as nx
import numpy as np
import pytest

from grd_viz.errors import GrdVizError
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.view.graph import (
    MaskSet,
    from_json,
    graph_diff,
    node_positions,
    read_graphml,
    reward_graph,
    summary_graph,
    to_dot,
    to_json,
    unrolled_graph,
    write_graphml,
)


def fixed_masks() -> MaskSet:
    """3 state dims, 2 action dims. Kept: s1 -> r, a0 -> r, s0 -> s1', s1 -> s1', a1 -> s2'."""
    probs = {
        "s2r": np.array([0.2, 0.9, 0.4]),
        "a2r": np.array([0.7, 0.1]),
        "s2s": np.array([[0.3, 0.8, 0.0], [0.0, 0.95, 0.0], [0.0, 0.0, 0.45]]),
        "a2s": np.array([[0.0, 0.0, 0.1], [0.0, 0.0, 0.6]]),
    }
    return MaskSet.from_arrays(probs, obs_labels=["pos", "vel", "noise"], act_labels=["push", "idle"])


def test_nodes_edges_and_attributes_of_the_unrolled_graph():
    g = unrolled_graph(fixed_masks(), slices=2)
    assert set(g.nodes) == {f"{v}@{t}" for t in (0, 1) for v in ("s0", "s1", "s2", "a0", "a1", "r")}
    assert set(g.edges) == {("s1@0", "r@0"), ("s1@1", "r@1"), ("a0@0", "r@0"), ("a0@1", "r@1"),
                            ("s0@0", "s1@1"), ("s1@0", "s1@1"), ("a1@0", "s2@1")}
    assert g.nodes["s1@1"] == {"label": "vel", "kind": "state", "index": 1, "slice": 1, "compact": True,
                               "reward_parent": True}
    assert g.edges["s0@0", "s1@1"] == {"prob": 0.8, "kept": True, "mask": "s2s", "lag": 1}
    assert g.edges["a0@1", "r@1"]["lag"] == 0
    # compact state K = 1: the reward parent s1 and its parents s0 (and itself)
    assert [g.nodes[f"s{i}@0"]["compact"] for i in range(3)] == [True, True, False]
    assert nx.is_directed_acyclic_graph(g)


def test_threshold_hiding_and_return_node():
    ms = fixed_masks()
    g = unrolled_graph(ms, slices=3, threshold=0.4)  # adds s2 -> r (0.4), s2 -> s2' (0.45)
    assert ("s2@2", "r@2") in g.edges and ("s2@0", "s2@1") in g.edges and not g.edges["s2@0", "s2@1"]["kept"]
    assert ("s0@0", "r@0") not in g.edges
    h = unrolled_graph(ms, slices=2, masks=("s2r", "a2r"), hide_unused=True)
    assert {d["label"] for _, d in h.nodes(data=True)} == {"vel", "push", "r_t", "r_t+1"}
    r = unrolled_graph(ms, slices=2, include_return=True)
    assert set(r.predecessors("R")) == {"r@0", "r@1"}
    with pytest.raises(GrdVizError, match="threshold"):
        unrolled_graph(ms, threshold=1.5)
    with pytest.raises(GrdVizError, match="K must be in 1..32"):
        unrolled_graph(ms, slices=0)


def test_summary_graph_marks_lags():
    s = summary_graph(fixed_masks())
    assert set(s.nodes) == {"s0", "s1", "s2", "a0", "a1", "r"}
    assert s.edges["s1", "s1"]["lag"] == 1 and s.edges["s1", "r"]["lag"] == 0
    assert len(s.edges) == 5


def test_exports_read_back_identical(tmp_path):
    g = unrolled_graph(fixed_masks(), slices=2, include_return=True)
    write_graphml(g, tmp_path / "g.graphml")
    back = read_graphml(tmp_path / "g.graphml")
    assert set(back.nodes) == set(g.nodes) and set(back.edges) == set(g.edges)
    for n in g.nodes:
        assert back.nodes[n] == g.nodes[n]
    for e in g.edges:
        assert back.edges[e] == g.edges[e]
    j = from_json(to_json(g))
    assert nx.utils.graphs_equal(j, g)
    assert json.loads(to_json(g))["edges"][0].keys() >= {"source", "target", "prob", "kept", "mask", "lag"}
    dot = to_dot(g)
    assert dot.startswith("digraph") and dot.count("->") == len(g.edges) and 'label="vel' in dot


def test_diff_of_a_graph_with_itself_is_empty_and_names_changes():
    a = fixed_masks()
    assert graph_diff(a, a) == {"gained": [], "lost": [], "changed": []}
    probs = {k: v.copy() for k, v in a.probs.items()}
    probs["s2r"][2], probs["a2r"][0] = 0.8, 0.3
    b = MaskSet.from_arrays(probs, obs_labels=a.obs_labels, act_labels=a.act_labels)
    d = graph_diff(a, b)
    assert [(r["mask"], r["source"]) for r in d["gained"]] == [("s2r", "noise")]
    assert [(r["mask"], r["source"]) for r in d["lost"]] == [("a2r", "push")]
    assert {round(abs(r["delta"]), 6) for r in d["changed"]} == {0.4}


def test_graph_of_a_trained_synthetic_checkpoint_draws_its_mask_and_the_evidence_picks_the_true_parents():
    """The shipped CausalChain model: the graph's reward parents are the ones its greedy mask
    keeps (x0, a parent of the parent x1, among them), and its evidence, on the 120 episodes it
    was taken on, confirms the env's three true parents and nothing else: x1, x3 and u0 (a cost
    its policy keeps small, p 3e-4 there; undecided on fewer episodes, test_evidence)."""
    from grd_viz.store.shipped import MODELS_DIR

    ckpt = load_checkpoint(MODELS_DIR / "CausalChain-grd-s0" / "checkpoint.pt")
    g = unrolled_graph(MaskSet.from_checkpoint(ckpt), slices=2)
    parents = {g.nodes[u]["label"] for u in g.predecessors("r@0")}
    s_kept, a_kept = ckpt.reward_parents()
    assert parents == set(s_kept) | set(a_kept) and {"x1", "x3", "u0"} <= parents
    truth = ckpt.env.true_masks
    true = {l for l, m in zip(ckpt.obs_labels, truth["s2r"]) if m} | {l for l,
                                                                      m in zip(ckpt.act_labels, truth["a2r"]) if m}
    confirmed = {e.label for e in ckpt.evidence.edges if e.state == "confirmed"}
    state = {e.label: e.state for e in ckpt.evidence.edges}
    assert true == {"x1", "x3", "u0"} and confirmed == true
    assert all(state[k] != "in a confirmed group" for k in true)
    first = MaskSet.from_checkpoint(ckpt, history_index=0)
    assert first.probs["s2s"].shape == (6, 6)


def test_the_default_view_is_the_reward_and_its_ancestors_within_the_edge_budget():
    """Humanoid-size masks (348 state dims, 17 actions): the default draws the edges into r and
    only dynamics edges that lead to a reward parent, the strongest first, at most 100 in all;
    the dims without a drawn edge have no row (no gaps)."""
    rng = np.random.default_rng(0)
    ds, da = 348, 17
    probs = {"s2r": (rng.random(ds) < 0.03) * rng.uniform(0.5, 1, ds), "a2r": rng.uniform(0, 1, da),
             "s2s": (rng.random((ds, ds)) < 0.02) * rng.uniform(0.5, 1, (ds, ds)),
             "a2s": (rng.random((da, ds)) < 0.05) * rng.uniform(0.5, 1, (da, ds))}
    ms = MaskSet.from_arrays(probs)
    full = unrolled_graph(ms, slices=2)
    g = reward_graph(ms, slices=2)
    into_r = [e for e in g.edges if g.nodes[e[1]]["kind"] == "reward"]
    assert full.number_of_edges() > 2000 and g.number_of_edges() == 100 and g.graph["dropped"] > 0
    assert len(into_r) == 2 * int((probs["s2r"] >= 0.5).sum() + (probs["a2r"] >= 0.5).sum())
    parents_next = {f"s{i}@1" for i in np.flatnonzero(probs["s2r"] >= 0.5)}
    dyn = [(u, v, d) for u, v, d in g.edges(data=True) if d["lag"]]
    assert dyn and all(v in parents_next for _, v, _ in dyn)
    weakest_kept = min(d["prob"] for _, _, d in dyn)
    assert all(d["prob"] <= weakest_kept + 1e-12 for u, v, d in full.edges(data=True)
               if d["lag"] and v in parents_next and (u, v) not in g.edges)
    rows = sorted({-y for (x, y) in node_positions(g).values() if x == 0.0})
    states = sorted({d["index"] for _, d in g.nodes(data=True) if d["kind"] == "state"})
    assert rows[:len(states)] == list(range(len(states)))  # one row per drawn state dim, no gaps
    assert g.nodes["r@0"]["label"] == "r_t" and g.nodes["r@1"]["label"] == "r_t+1"


def test_reward_parent_outlines_follow_the_drawn_edges():
    g = unrolled_graph(fixed_masks(), slices=1, threshold=0.35)  # s2 -> r at 0.4 is drawn, so s2 is outlined
    assert g.nodes["s2@0"]["reward_parent"] and ("s2@0", "r@0") in g.edges
    assert not unrolled_graph(fixed_masks(), slices=1).nodes["s2@0"]["reward_parent"]  # greedy: dropped
