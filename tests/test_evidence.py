"""The evidence of the reward edges: its statistics on data with a known answer, its placebos, and
a short training run whose true reward parents it confirms."""

import math

import numpy as np
import pytest

from grd_viz.learn import evidence as ev
from grd_viz.learn.buffer import ReplayBuffer


def known_buffer(seed: int, episodes: int = 120, T: int = 40, weights=(1.0, 0.5, 0.2, 0.0, 0.0, 0.0)):
    """Episodes of independent inputs whose per-step reward is sum_i w_i x_i + noise: input i's
    unique share of the per-step returns' variance is w_i^2 Var(mean_t x_i) / Var(y)."""
    rng = np.random.default_rng(seed)
    d = len(weights)
    buf = ReplayBuffer(episodes * T, d - 1, 1)
    w = np.array(weights)
    shares = []
    for _ in range(episodes):
        level = rng.normal(0, 1, d)  # an episode-level offset, so inputs vary between episodes
        x = level + rng.normal(0, 1, (T, d))
        r = x @ w + rng.normal(0, 0.5, T)
        for t in range(T):
            buf.add(x[t, :-1], x[t, -1:], x[t, :-1], False, r[t])
        buf.end_episode(float(r.sum()))
    var_mean = 1.0 + 1.0 / T  # Var(mean_t x_i) for one input: the level's and the steps'
    var_y = float(np.sum(w ** 2) * var_mean + 0.25 / T)
    shares = w ** 2 * var_mean / var_y
    labels = ([f"x{i}" for i in range(d - 1)], ["u0"])
    return buf, labels, shares


def test_student_t_tail_and_normal_quantile_by_their_known_values():
    assert ev.t_sf(np.array([2.0]), 10)[0] == pytest.approx(0.036694017385370196, rel=1e-6)  # scipy.stats.t.sf
    assert ev.t_sf(np.array([-1.0]), 5)[0] == pytest.approx(0.8183912661754314, rel=1e-6)
    assert ev._norm_ppf(0.975) == pytest.approx(1.959963984540054, rel=1e-9)


def test_benjamini_hochberg():
    p = np.array([0.001, 0.008, 0.039, 0.041, 0.042, 0.06, 0.074, 0.205])
    assert ev.benjamini_hochberg(p, 0.05).tolist() == [True, True, False, False, False, False, False, False]
    assert not ev.benjamini_hochberg(np.array([0.5, 0.9]), 0.1).any()


def test_on_a_known_answer_nulls_reject_at_most_their_level_and_the_intervals_cover():
    nulls, placebos, covered, found = [], [], [], []
    for seed in range(12):
        buf, labels, shares = known_buffer(seed)
        e = ev.take(buf, labels, 0, seed)
        truth = shares > 0
        nulls += [x.p for x, t in zip(e.edges, truth) if not t]
        placebos += list(e.placebo_p)
        covered += [x.low <= s <= x.high for x, s in zip(e.edges, shares)]
        found += [x.state == "confirmed" for x, t in zip(e.edges, truth) if t]
    nulls, placebos = np.array(nulls), np.array(placebos)
    for alpha in (0.05, 0.1, 0.2):  # p-values of inputs of no effect are at least uniform (conservative)
        assert np.mean(nulls < alpha) <= alpha + 0.03 and np.mean(placebos < alpha) <= alpha + 0.03, alpha
    assert np.mean(covered) >= 0.8
    assert np.mean(found) >= 0.9  # shares of 0.8, 0.2 and 0.03, on 120 episodes


def test_a_placebo_is_never_confirmed_even_beside_the_real_edges():
    """The placebos through Benjamini-Hochberg with the real edges: none passes."""
    for seed in range(6):
        buf, labels, _ = known_buffer(seed)
        e = ev.take(buf, labels, 0, seed)
        p = np.array([x.p for x in e.edges] + list(e.placebo_p))
        passed = ev.benjamini_hochberg(p, e.settings["q"])
        assert not passed[len(e.edges):].any()


def test_the_same_buffer_at_another_reward_scale_gives_the_same_states():
    buf, labels, _ = known_buffer(0)
    base = ev.take(buf, labels, 0, 0)
    for c in (0.1, 10.0):
        buf.episodes = {k: (s, n, r * c) for k, (s, n, r) in buf.episodes.items()}
        other = ev.take(buf, labels, 0, 0)
        assert [x.state for x in other.edges] == [x.state for x in base.edges]
        buf.episodes = {k: (s, n, r / c) for k, (s, n, r) in buf.episodes.items()}


def test_too_few_episodes_take_no_evidence():
    buf, labels, _ = known_buffer(0, episodes=10)
    assert ev.take(buf, labels, 0, 0) is None


def test_the_payload_round_trips():
    buf, labels, _ = known_buffer(1, episodes=40)
    e = ev.take(buf, labels, 7, 1)
    back = ev.Evidence.from_payload(e.to_payload())
    assert back == e or [x.state for x in back.edges] == [x.state for x in e.edges]
    assert math.isfinite(back.floor) and back.step == 7


@pytest.fixture(scope="module")
def evidence_run(chain_run):
    """CausalChain, 5000 steps (100 episodes), the evidence taken at 2500 and 5000."""
    return chain_run


def test_a_short_run_confirms_the_true_reward_parents_and_not_the_distractors(evidence_run):
    """Its reward parents x1, x3, u0 are confirmed at the last evaluation; x5 (noise of its own)
    and x4, u2 (reaching no reward) are not."""
    from grd_viz.learn.runstate import load_checkpoint

    ck = load_checkpoint(evidence_run)
    e = ck.evidence
    assert e is not None and e.episodes == 100 and e.step == 5000
    state = {x.label: x.state for x in e.edges}
    assert [state[k] for k in ("x1", "x3", "u0")] == ["confirmed"] * 3, state
    assert all(state[k] != "confirmed" for k in ("x4", "x5", "u2")), state
    h = ck.history.evidence  # taken at both evaluations, in the history
    assert h["state"].shape == (2, 9) and (h["state"] >= 0).all()


def test_the_command_info_and_the_exports_carry_the_evidence(evidence_run, tmp_path, capsys):
    import json

    import networkx as nx

    from grd_viz.cli import main

    assert main(["evidence", str(evidence_run.parent), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["taken"].startswith("taken on 100 episodes") and out["source"] == "buffer" and len(out["edges"]) == 9
    assert main(["info", str(evidence_run), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    x1 = next(p for p in info["reward_parents"]["state"] if p["label"] == "x1")
    assert x1["evidence"] == "confirmed" and x1["effect_low"] <= x1["effect"]
    assert main(["graph", str(evidence_run), "-o", str(tmp_path / "g.json")]) == 0
    g = nx.node_link_graph(json.loads((tmp_path / "g.json").read_text()), edges="edges")
    into_r = [d for u, v, d in g.edges(data=True) if d["mask"] in ("s2r", "a2r")]
    assert into_r and all(d["evidence"] in ev.STATES and {"effect", "effect_low", "effect_high", "p", "group",
                                                          "group_evidence"} <= set(d) for d in into_r)
    assert main(["graph", str(evidence_run), "-o", str(tmp_path / "g.graphml")]) == 0
    gm = nx.read_graphml(tmp_path / "g.graphml")
    assert any(d.get("evidence") == "confirmed" for _, _, d in gm.edges(data=True))


def test_the_evidence_is_stored_in_a_checkpoint_without_its_buffer(evidence_run, tmp_path, capsys):
    """--save writes it into the checkpoint; a copy without the buffer then prints what it stores."""
    import shutil

    from grd_viz.cli import main
    from grd_viz.learn.runstate import load_checkpoint

    run = tmp_path / "run"
    shutil.copytree(evidence_run.parent, run)
    assert main(["evidence", str(run), "--save"]) == 0
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(run / "checkpoint.pt", alone / "checkpoint.pt")
    capsys.readouterr()
    assert main(["evidence", str(alone)]) == 0
    assert "stored in the checkpoint (step 5000" in capsys.readouterr().out
    assert load_checkpoint(alone / "checkpoint.pt").evidence.episodes == 100
    empty = tmp_path / "empty"
    empty.mkdir()
    ck = load_checkpoint(evidence_run)
    import torch

    from grd_viz.store.checkpoint import save_atomic

    data = torch.load(evidence_run, weights_only=True)
    data["evidence"] = None
    save_atomic(data, empty / "checkpoint.pt")
    assert main(["evidence", str(empty)]) == 2
    assert "no buffer of step 5000" in capsys.readouterr().err and ck.step == 5000


def test_evidence_in_a_state_this_version_does_not_name_is_set_aside_with_a_one_line_warning(
        evidence_run, tmp_path, capsys):
    """The weights still load (nothing is lost), the evidence and its history are dropped, not
    guessed, and the warning says how to take them again."""
    import torch

    from grd_viz.cli import main
    from grd_viz.learn.runstate import load_checkpoint
    from grd_viz.store.checkpoint import save_atomic

    data = torch.load(evidence_run, weights_only=True)
    data["evidence"]["edges"][0]["state"] = "absent"
    save_atomic(data, tmp_path / "checkpoint.pt")
    with pytest.warns(UserWarning, match="'absent'.*grd-viz evidence .* --save"):
        ck = load_checkpoint(tmp_path / "checkpoint.pt")
    assert ck.evidence is None and ck.history.evidence == {} and ck.step == 5000
    capsys.readouterr()
    assert main(["info", str(tmp_path)]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if "set aside" in line]
    assert len(warned) == 1 and warned[0].startswith("grd-viz: warning: ")


def test_a_checkpoint_without_its_buffer_takes_evidence_on_episodes_of_its_own_policy(evidence_run, tmp_path, capsys):
    """--collect N rolls the stochastic policy out N episodes and tests the edges on them; the
    stored evidence says where its episodes came from; too few episodes is a one-line error."""
    import shutil

    from grd_viz.cli import main
    from grd_viz.learn.runstate import load_checkpoint

    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(evidence_run, alone / "checkpoint.pt")
    assert main(["evidence", str(alone), "--collect", "5"]) == 2
    assert "at least 20 episodes" in capsys.readouterr().err
    assert main(["evidence", str(alone), "--collect", "60", "--save"]) == 0
    capsys.readouterr()
    ck = load_checkpoint(alone / "checkpoint.pt")
    e = ck.evidence
    assert e.source == "collected" and e.episodes == 60 and e.step == 5000
    state = {x.label: x.state for x in e.edges}
    assert state["x1"] == "confirmed" and all(state[k] != "confirmed" for k in ("x4", "x5", "u2")), state
    assert main(["evidence", str(alone)]) == 0
    assert "60 episodes collected by its policy" in capsys.readouterr().out
    from grd_viz.learn.evaluation import collect
    from grd_viz.view.rollout import open_env

    env = open_env(ck)
    a, b = (collect(ck.agent(), env, 3, 5, 1000) for _ in range(2))  # the same seed, the same episodes
    assert a.size == b.size > 0 and np.array_equal(a.act[:a.size], b.act[:b.size])


def test_the_graph_page_shows_the_evidence_table_and_its_history(evidence_run, monkeypatch):
    from pathlib import Path

    from streamlit.testing.v1 import AppTest

    monkeypatch.setenv("GRD_VIZ_FOLDER", str(evidence_run.parent.parent))
    at = AppTest.from_file(str(Path(__file__).resolve().parent.parent / "app" / "dashboard.py"), default_timeout=120)
    at.run()
    at.switch_page("views/graph.py").run()
    assert not at.exception
    table = next(d.value for d in at.dataframe if "effect" in d.value.columns)
    assert len(table) == 9 and set(table["evidence"]) <= {*ev.STATES, "confirmed (as a group)"}
    assert "Detection floor" in " ".join(m.value for m in at.markdown)
    assert any(c.proto.spec and "evidence of each reward edge" in c.proto.spec for c in at.get("plotly_chart"))
