"""One owner of a reward edge (grd_viz.learn.edges): every view says the same of each edge."""

import json
from pathlib import Path

import numpy as np
import pytest

from grd_viz.learn.edges import reward_edges
from grd_viz.learn.evidence import STATES, EdgeEvidence
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.store.shipped import MODELS_DIR

from .forked_cli import run_many

APP = str(Path(__file__).resolve().parent.parent / "app" / "dashboard.py")
SHIPPED = sorted(p for p in MODELS_DIR.glob("*/checkpoint.pt") if load_checkpoint(p).masks is not None)


def test_kept_is_the_greedy_mask_and_evidence_rides_along():
    probs = {"s2r": np.array([0.9, 0.2]), "a2r": np.array([0.6])}
    greedy = {"s2r": np.array([1.0, 0.0]), "a2r": np.array([0.0])}  # a greedy value, not P(edge), decides
    ev = [EdgeEvidence("state", 0, "x0", "confirmed", 0.2, 0.1, 0.3, 0.001),
          EdgeEvidence("state", 1, "x1", "in a confirmed group", 0.0, 0.0, 0.01, 0.3, "g1", "confirmed"),
          EdgeEvidence("action", 0, "u0", "supported", 0.01, 0.0, 0.02, 0.04)]
    rows = reward_edges(["x0", "x1"], ["u0"], probs, greedy, ev)
    assert [(e.label, e.mask, e.kept, e.state) for e in rows] == [
        ("x0", "s2r", True, "confirmed"), ("x1", "s2r", False,
                                           "in a confirmed group"), ("u0", "a2r", False, "supported")]
    assert rows[1].found and rows[1].attributes()["group"] == "g1"
    assert rows[1].attributes()["group_evidence"] == "confirmed"
    assert reward_edges(["x0"], ["u0"], None, None, None) == []  # a method without masks has no reward edges
    assert all(e.attributes() == {} for e in reward_edges(["x0", "x1"], ["u0"], probs, greedy, None))


def test_a_confirmed_group_that_holds_an_edge_is_named_with_its_members():
    from grd_viz.learn.edges import groups_note
    from grd_viz.learn.evidence import Evidence, GroupEvidence

    edges = [EdgeEvidence("state", 0, "p", "in a confirmed group", 0.0, 0.0, 0.1, 0.3, "g2", "confirmed"),
             EdgeEvidence("state", 1, "e", "in a confirmed group", 0.0, 0.0, 0.1, 0.4, "g2", "confirmed"),
             EdgeEvidence("action", 0, "u", "undecided", 0.0, 0.0, 0.1, 0.5, "g1", "undecided")]
    groups = [GroupEvidence("g1", ["p", "e", "u"], "undecided", 0.1, 0.0, 0.2, 0.2),
              GroupEvidence("g2", ["p", "e"], "confirmed", 0.3, 0.1, 0.5, 0.001)]
    ev = Evidence(0, 40, 0.01, 0.1, edges, {}, groups)
    assert groups_note(ev) == "Group g2, confirmed together (the data cannot tell its members apart): p, e."
    ev.edges[0].state = ev.edges[1].state = "confirmed"
    assert groups_note(ev) == ""


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.parent.name)
def test_info_evidence_the_graph_export_and_the_graph_page_say_the_same_state_of_every_edge(path, tmp_path,
                                                                                            monkeypatch):
    from streamlit.testing.v1 import AppTest

    ckpt = load_checkpoint(path)
    truth = {e.label: e.state for e in ckpt.reward_edges()}
    res = run_many([["info", str(path), "--json"], ["evidence", str(path), "--json"],
                    ["graph", str(path), "-o", str(tmp_path / "g.json")]], tmp_path)
    assert all(r.returncode == 0 for r in res), [r.stderr for r in res]
    info, evidence = json.loads(res[0].stdout), json.loads(res[1].stdout)
    said = {"info": {p["label"]: p.get("evidence", "") for kind in ("state", "action")
                     for p in info["reward_parents"][kind]},
            "evidence --json": {e["label"]: e["evidence"] for e in evidence["edges"]}}
    g = json.loads((tmp_path / "g.json").read_text())
    labels = {n["id"]: n["label"] for n in g["nodes"]}
    said["graph JSON"] = {labels[e["source"]]: e.get("evidence", "") for e in g["edges"] if e["mask"] in ("s2r", "a2r")}
    monkeypatch.setenv("GRD_VIZ_FOLDER", str(path.parent.parent))
    at = AppTest.from_file(APP, default_timeout=120)
    at.run()
    at.sidebar.selectbox(key="chosen_widget").set_value(str(path)).run()
    at.switch_page("views/graph.py").run()
    assert not at.exception
    table = next((d.value for d in at.dataframe if "effect" in d.value.columns), None)
    if ckpt.evidence is not None:
        said["Graph page"] = {edge.removesuffix(" → r"): state for edge, state in zip(table["edge"], table["evidence"])}
    else:
        assert table is None
    assert set(said["evidence --json"]) == set(truth) or ckpt.evidence is None
    for view, states in said.items():
        for label, state in states.items():
            assert state == truth[label], f"{view} says {label} is {state!r}, the rows {truth[label]!r}"
    assert set(truth.values()) <= {*STATES, ""}
