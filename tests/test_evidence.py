"""The evidence of the reward edges: its statistics on data with a known answer, proxies of a
parent (an echo, a parent of a parent) against the doubly robust test, groups for what the data
cannot tell apart, its placebos, and a short training run whose true reward parents it finds."""

import math

import numpy as np
import pytest

from grd_viz.learn import dml
from grd_viz.learn import evidence as ev
from grd_viz.learn.buffer import ReplayBuffer


def known_buffer(seed: int, episodes: int = 120, T: int = 40, weights=(1.0, 0.5, 0.2, 0.0, 0.0, 0.0)):
    """Episodes of independent inputs whose per-step reward is sum_i w_i x_i + noise: input i's
    unique share of the per-step returns' variance is w_i^2 Var(mean_t x_i) / Var(y)."""
    rng = np.random.default_rng(seed)
    d = len(weights)
    buf = ReplayBuffer(episodes * T, d - 1, 1)
    w = np.array(weights)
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


def proxy_buffer(seed: int, episodes: int = 80, T: int = 100, echo_noise: float = 0.5):
    """A Markov system with the proxies that fooled an elimination: parents p and c, an echo of p
    (e_t = 0.9 p_{t-1} + noise), a parent of a parent (q drives c), noise n; r = p + c + noise.
    An episode's own level and a policy that changes over the buffer make episodes differ."""
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(episodes * T, 5, 1)
    for k in range(episodes):
        drift = k / episodes
        p, e, q, c, n = rng.normal(0, 1, 5)
        for _ in range(T):
            u = np.tanh(drift * p) + 0.5 * rng.normal()
            s = np.array([p, e, q, c, n])
            r = p + c + 0.1 * rng.normal()
            p2 = 0.8 * p + 0.6 * rng.normal()
            e2 = 0.9 * p + echo_noise * rng.normal()
            q2 = 0.8 * q + 0.6 * rng.normal()
            c2 = 0.6 * c + 0.6 * q + 0.4 * rng.normal()
            n2 = 0.7 * n + rng.normal()
            buf.add(s, [u], np.array([p2, e2, q2, c2, n2]), False, r)
            p, e, q, c, n = p2, e2, q2, c2, n2
        buf.end_episode(float(np.sum(buf.dense[buf.size - T:buf.size])))
    return buf, (["p", "e", "q", "c", "n"], ["u"])


def test_the_distributions_by_their_known_values():
    assert dml.t_sf(np.array([2.0]), 10)[0] == pytest.approx(0.036694017385370196, rel=1e-6)  # scipy.stats.t.sf
    assert dml.t_sf(np.array([-1.0]), 5)[0] == pytest.approx(0.8183912661754314, rel=1e-6)
    assert dml.norm_ppf(0.975) == pytest.approx(1.959963984540054, rel=1e-9)
    assert dml.t_ppf(0.975, 10) == pytest.approx(2.2281388519649385, rel=1e-6)
    for x in (0.5, 2.0, 4.0):  # F with 2 numerator degrees of freedom: sf = (1 + 2 x / d2)^(-d2 / 2)
        assert dml.f_sf(x, 2, 50) == pytest.approx((1 + 2 * x / 50) ** -25, rel=1e-9)
        assert 1 - dml.ncf_cdf(x, 2, 50, 0.0) == pytest.approx(dml.f_sf(x, 2, 50), rel=1e-9)
    rng = np.random.default_rng(0)  # the noncentral F against its definition
    num = ((rng.normal(size=(200_000, 2)) + [math.sqrt(6.0), 0.0]) ** 2).sum(1) / 2
    sample = num / (rng.chisquare(40, 200_000) / 40)
    assert dml.ncf_cdf(3.0, 2, 40, 6.0) == pytest.approx(np.mean(sample <= 3.0), abs=0.005)


def test_benjamini_hochberg():
    p = np.array([0.001, 0.008, 0.039, 0.041, 0.042, 0.06, 0.074, 0.205])
    assert dml.benjamini_hochberg(p, 0.05).tolist() == [True, True, False, False, False, False, False, False]
    assert not dml.benjamini_hochberg(np.array([0.5, 0.9]), 0.1).any()


def test_holm():
    p = np.array([0.03, 0.001, 0.012, 0.2, 0.02])
    # 0.001 <= 0.1/5, 0.012 <= 0.1/4, 0.02 <= 0.1/3, 0.03 <= 0.1/2, 0.2 > 0.1/1
    assert dml.holm(p, 0.1).tolist() == [True, True, True, False, True]
    # step-down: 0.03 > 0.1/4 stops it, so 0.031 (<= 0.1/3) and 0.04 (<= 0.1/2) do not pass either
    assert dml.holm(np.array([0.03, 0.001, 0.031, 0.2, 0.04]), 0.1).tolist() == [False, True, False, False, False]
    assert not dml.holm(np.zeros(0), 0.1).any()
    rng = np.random.default_rng(0)  # under the global null, any rejection in at most `level` of the families
    assert np.mean([dml.holm(rng.uniform(size=20), 0.1).any() for _ in range(4000)]) <= 0.1 + 0.015


def test_the_score_test_is_calibrated_and_its_interval_excludes_0_exactly_when_p_is_below_005():
    """On independent residuals the p-values are uniform or conservative, and the interval's lower
    end is above 0 exactly when p < 0.05 (the interval is the test inverted), for the score test
    and for Wald's form of the same regression."""
    rng = np.random.default_rng(1)
    ps, agree = [], []
    for _ in range(600):
        eps = rng.normal(size=60) * (1 + rng.random(60))
        xi = np.stack([rng.normal(size=60), rng.normal(size=60) ** 2 - 1], 1)
        t = dml.hotelling_test(eps, xi, 1.0)
        ps.append(t.p)
        agree.append((t.low > 0) == (t.p < 0.05))
        w = dml.wald_test(eps, xi, 1.0)  # the alternative the bench measures: its interval is its own test's
        agree.append((w.low > 0) == (w.p < 0.05))
    ps = np.array(ps)
    for alpha in (0.05, 0.1, 0.2):
        assert np.mean(ps < alpha) <= alpha + 0.02, alpha
    assert all(agree)
    eps = rng.normal(size=80)
    strong = dml.hotelling_test(eps + 0.8 * (x := rng.normal(size=(80, 2)))[:, 0], x, 1.0)
    assert strong.p < 0.01 and 0 < strong.low <= strong.effect <= strong.high


def test_a_group_s_effect_lies_in_its_interval_where_the_data_bound_no_upper_end():
    """Twelve heavy-tailed directions at 100 episodes (a group's test): the set of coefficients
    the test keeps is often unbounded, and the least share is still searched along every other
    ray, the one toward 0 among them, so the effect never lies outside its own interval."""
    g = np.random.default_rng(0)
    significant = 0
    for _ in range(200):
        xi = g.standard_t(2, size=(100, 12)) * g.uniform(0.2, 3, 12)
        beta = np.zeros(12)
        beta[g.integers(0, 12)] = g.uniform(0.1, 2)
        eps = xi @ beta + g.standard_t(2, 100)
        t = dml.hotelling_test(eps, xi, float(np.var(eps)) * 2)
        if t.p < 0.05:
            significant += 1
            assert 0 < t.low <= t.effect <= t.high, (t.p, t.effect, t.low, t.high)
    assert significant >= 10


def test_on_a_known_answer_nulls_reject_at_most_their_level_and_the_intervals_cover():
    """At the levels the evidence decides with, inputs of no effect and shadows (exact nulls) pass
    at most about their level and the structured placebos at most twice it (the run's calibration
    rule); the 95% and 90% intervals (the same test at either level) cover the true shares; the
    parents are confirmed."""
    nulls, shadows, structured, covered, covered90, found = [], [], [], [], [], []
    for seed in range(8):
        buf, labels, shares = known_buffer(seed)
        e = ev.take(buf, labels, 0, seed)
        e90 = ev.take(buf, labels, 0, seed, ev.EvidenceSettings(level=0.9))  # the same test at another level
        for x, y in zip(e.edges, e90.edges):
            assert x.p == y.p and x.effect == y.effect and x.low <= y.low <= y.high <= x.high
            assert (y.low > 0) == (x.p < 0.1)
        covered90 += [x.low <= s <= x.high for x, s in zip(e90.edges, shares)]
        truth = shares > 0
        nulls += [x.p for x, t in zip(e.edges, truth) if not t]
        shadows += e.placebo_p["shadow"]
        structured += [p for k in ("echo", "lead", "slow") for p in e.placebo_p[k]]
        covered += [x.low <= s <= x.high for x, s in zip(e.edges, shares)]
        found += [x.state == "confirmed" for x, t in zip(e.edges, truth) if t]
        for x in e.edges:  # one estimator: a confirmed edge's interval excludes 0, a share is never below 0
            assert x.low >= 0 and (x.low > 0) == (x.p < 0.05)
    nulls, shadows, structured = np.array(nulls), np.array(shadows), np.array(structured)
    for alpha in (0.05, 0.1):
        assert np.mean(nulls < alpha) <= alpha + 0.04 and np.mean(shadows < alpha) <= alpha + 0.03, alpha
        assert np.mean(structured < alpha) <= 2 * alpha, alpha
    assert np.mean(covered) >= 0.9 and np.mean(covered90) >= 0.8
    assert np.mean(found) >= 0.9  # shares of 0.8, 0.2 and 0.03, on 120 episodes


def test_the_test_reads_a_candidate_s_products_where_the_return_model_reads_them():
    """r = x0 x1 + 0.5 x2 on inputs of zero mean: x0's and x1's effect passes only through their
    product, which z and z^2 of either alone cannot see; with ``products`` the test reads each
    candidate's products with the others too (the return model having chosen the products), and
    finds both, while the inputs of no effect stay unconfirmed."""
    rng = np.random.default_rng(3)
    episodes, T = 150, 40
    buf = ReplayBuffer(episodes * T, 4, 1)
    for _ in range(episodes):
        x = rng.normal(0, 1, 5) + rng.normal(0, 1, (T, 5))
        r = x[:, 0] * x[:, 1] + 0.5 * x[:, 2] + rng.normal(0, 0.5, T)
        for t in range(T):
            buf.add(x[t, :-1], x[t, -1:], x[t, :-1], False, r[t])
        buf.end_episode(float(r.sum()))
    labels = ([f"x{i}" for i in range(4)], ["u0"])
    main = ev.take(buf, labels, 0, 0)
    both = ev.take(buf, labels, 0, 0, ev.EvidenceSettings(products="all"))
    assert both.settings["pairs"] and both.settings["products"] == "all"
    assert all(e.state != "confirmed" for e in main.edges[:2])
    assert [e.state for e in both.edges[:3]] == ["confirmed"] * 3
    assert all(e.state != "confirmed" for e in both.edges[3:])
    for e in both.edges:  # still one estimator
        assert e.low >= 0 and (e.low > 0) == (e.p < 0.05)


def test_the_test_reading_z_clipped_keeps_one_estimator_and_needs_a_hinge_to_read():
    """``clip`` adds z clipped at +-1 to what the test reads of each candidate and of each placebo:
    the same parents are confirmed, p and the interval agree, and knots without a hinge at a
    positive first knot are refused."""
    buf, labels, shares = known_buffer(0)
    e = ev.take(buf, labels, 0, 0, ev.EvidenceSettings(clip=True))
    assert [x.state == "confirmed" for x in e.edges[:2]] == [True, True]
    for x in e.edges:
        assert x.low >= 0 and (x.low > 0) == (x.p < 0.05)
    assert len(e.placebo_p["echo"]) == len(ev.take(buf, labels, 0, 0).placebo_p["echo"])
    with pytest.raises(ValueError, match="first knot"):
        ev.take(buf, labels, 0, 0, ev.EvidenceSettings(clip=True, knots=(0.0, 1.0)))
    assert e.settings["clip"] and "clip" not in ev.take(buf, labels, 0, 0).settings
    with pytest.raises(ValueError, match="products 'every'"):
        ev.take(buf, labels, 0, 0, ev.EvidenceSettings(products="every"))


def test_the_test_reading_z_cubed_sees_an_odd_term_that_z_and_z_squared_cannot():
    """r = x0^3 - 6 x0 + 0.5 x1 with each episode's level L ~ N(0, 1) under unit step noise: the
    episode mean of x0's term is L^3 - 3 L, a Hermite polynomial orthogonal to L and L^2, so z and
    z^2 of x0 read none of it; with ``cube`` the test reads z^3 too and confirms both parents, the
    inputs of no effect stay unconfirmed, one estimator is kept, and cube with clip is refused."""
    rng = np.random.default_rng(3)
    episodes, T = 150, 40
    buf = ReplayBuffer(episodes * T, 4, 1)
    for _ in range(episodes):
        x = rng.normal(0, 1, 5) + rng.normal(0, 1, (T, 5))
        r = x[:, 0] ** 3 - 6 * x[:, 0] + 0.5 * x[:, 1] + rng.normal(0, 0.5, T)
        for t in range(T):
            buf.add(x[t, :-1], x[t, -1:], x[t, :-1], False, r[t])
        buf.end_episode(float(r.sum()))
    labels = ([f"x{i}" for i in range(4)], ["u0"])
    plain = ev.take(buf, labels, 0, 0)
    cubed = ev.take(buf, labels, 0, 0, ev.EvidenceSettings(cube=True, basis=3))
    assert plain.edges[0].state != "confirmed"
    assert [e.state for e in cubed.edges[:2]] == ["confirmed"] * 2
    assert all(e.state != "confirmed" for e in cubed.edges[2:])
    assert cubed.edges[0].effect > 10 * plain.edges[0].effect
    for e in cubed.edges:
        assert e.low >= 0 and (e.low > 0) == (e.p < 0.05)
    assert cubed.settings["cube"] and "cube" not in plain.settings
    with pytest.raises(ValueError, match="choose one"):
        ev.take(buf, labels, 0, 0, ev.EvidenceSettings(cube=True, clip=True))


def test_an_echo_and_a_parent_of_a_parent_are_not_confirmed_alone_and_the_placebos_match_them():
    """The doubly robust test against every other input: the echo of a parent, the parent of a
    parent and the noise are confirmed alone no more often than a valid test's nulls (at most 3 of
    their 18 tests: Binomial(18, 0.05) exceeds 3 with probability 0.011, where an elimination that
    keeps a proxy for its parent confirms the echo on most buffers), while the parents are found;
    the structured placebos, built to look like such proxies, pass about as often as they do."""
    states, proxies, placebos = {}, [], []
    for seed in range(6):
        buf, labels = proxy_buffer(seed)
        e = ev.take(buf, labels, 0, seed)
        for x in e.edges:
            states.setdefault(x.label, []).append(x.state)
        proxies += [x.p < 0.05 for x in e.edges if x.label in ("e", "q", "n")]
        placebos += [p < 0.05 for k in ("echo", "lead", "slow") for p in e.placebo_p[k]]
    assert sum(s == "confirmed" for k in ("e", "q", "n") for s in states[k]) <= 3, states
    assert sum(s in ("confirmed", "in a confirmed group") for k in ("p", "c") for s in states[k]) >= 10, states
    assert np.mean(placebos) <= 0.1 and abs(np.mean(placebos) - np.mean(proxies)) <= 0.1


def test_a_parent_with_a_near_copy_is_confirmed_as_a_group_not_alone():
    """An echo that copies its parent's last value almost exactly: the echo is never confirmed
    alone, and the parent is found in a confirmed group with it. Only the parent's last step of
    each episode has no copy in the inputs (its echo falls in the next observation), so a valid
    test may now and then confirm the parent alone, a true discovery; never the echo."""
    grouped = 0
    for seed in range(8):
        buf, labels = proxy_buffer(seed, echo_noise=0.02)
        e = ev.take(buf, labels, 0, seed)
        state = {x.label: x for x in e.edges}
        assert state["e"].state != "confirmed"
        assert state["p"].state in ("confirmed", "in a confirmed group")
        if state["p"].state == "in a confirmed group":
            assert state["p"].group == state["e"].group and state["p"].group_state == "confirmed"
            group = next(g for g in e.groups if g.id == state["p"].group)
            assert {"p", "e"} <= set(group.members) and group.state == "confirmed"
            grouped += 1
    assert grouped >= 6


def test_placebos_beside_the_real_edges_are_seldom_confirmed():
    """The placebos through Holm's correction with the real edges, over 8 buffers: a placebo is
    confirmed on at most 2 of the 8 runs (Holm bounds the chance of any at the familywise level,
    0.1), while the parents still are; the structured placebos
    pass p < 0.05 at their level pooled, and at most 2 of the 8 runs mark themselves not
    calibrated: a run's flag compares 54 placebos, built from 6 inputs, with 2 alpha, so a
    valid test still raises it on some runs (6 of 54 at a rate of 0.05: about 1 run in 10)."""
    with_placebo = discoveries = flagged = 0
    structured = []
    for seed in range(8):
        buf, labels, _ = known_buffer(seed)
        e = ev.take(buf, labels, 0, seed)
        fake = [p for k in ("shadow", "echo", "lead", "slow") for p in e.placebo_p[k]]
        passed = dml.holm(np.array([x.p for x in e.edges] + fake), e.settings["familywise"])
        with_placebo += bool(passed[len(e.edges):].any())
        discoveries += int(passed[:len(e.edges)].sum())
        flagged += not e.calibrated
        structured += [p < 0.05 for k in ("echo", "lead", "slow") for p in e.placebo_p[k]]
    assert discoveries >= 8 * 3 and with_placebo <= 2
    assert np.mean(structured) <= 0.075 and flagged <= 2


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


def test_the_payload_round_trips_and_another_tests_evidence_is_refused():
    buf, labels, _ = known_buffer(1, episodes=40)
    e = ev.take(buf, labels, 7, 1)
    back = ev.Evidence.from_payload(e.to_payload())
    assert [x.state for x in back.edges] == [x.state for x in e.edges] and back.groups == e.groups
    assert math.isfinite(back.floor) and back.step == 7 and back.placebo_p == e.placebo_p
    old = e.to_payload()
    old["settings"].pop("test")
    with pytest.raises(ev.UnknownState, match="another test"):
        ev.Evidence.from_payload(old)


@pytest.fixture(scope="module")
def evidence_run(chain_run):
    """CausalChain, 5000 steps (100 episodes), the evidence taken at 2500 and 5000."""
    return chain_run


def test_a_short_run_finds_the_true_reward_parents_and_confirms_no_distractor_alone(evidence_run):
    """At the last evaluation its strong state parent x1 is confirmed, and x3, whose share of the
    returns is a tenth of x1's, is at least supported (p < 0.05: at 100 episodes, 0.017 on seed 0,
    short of Holm's 0.1/8 over the nine edges); x5 (noise of its own) and x4, u2 (reaching no
    reward) are not confirmed alone. Its
    third parent, u0 (the cost -2 (u0 - 0.5)^2), varies little between episodes once the policy
    holds u0 near 0.5: at 100 episodes its p is 0.06-0.15 over seeds 0-2 (0.07 at 200), so it is
    undecided, and the evidence must not call it negligible."""
    from grd_viz.learn.runstate import load_checkpoint

    ck = load_checkpoint(evidence_run)
    e = ck.evidence
    assert e is not None and e.episodes == 100 and e.step == 5000 and e.calibrated
    state = {x.label: x.state for x in e.edges}
    assert state["x1"] in ("confirmed", "in a confirmed group"), state
    assert state["x3"] in ("confirmed", "in a confirmed group", "supported"), state
    assert state["u0"] != "negligible", state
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
    assert out["calibrated"] is True and 0 <= out["placebo_rate"] <= 0.1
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
    """--collect N plays N episodes with the stochastic policy's actions (replayed from its other
    episodes by default, on the state with --actions policy) and tests the edges on them; the
    stored evidence says where its episodes came from; too few episodes is a one-line error."""
    import shutil

    from grd_viz.cli import main
    from grd_viz.learn.runstate import load_checkpoint

    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(evidence_run, alone / "checkpoint.pt")
    assert main(["evidence", str(alone), "--collect", "5"]) == 2
    assert "at least 20 episodes" in capsys.readouterr().err
    assert main(["evidence", str(alone), "--actions", "policy"]) == 2
    err = capsys.readouterr().err
    assert "add --collect N" in err and len(err.strip().splitlines()) == 1
    for actions, source, said in (("policy", "collected", "collected by its policy"),
                                  ("replayed", "replayed", "replaying its policy's actions")):
        assert main(["evidence", str(alone), "--collect", "60", "--actions", actions, "--save"]) == 0
        capsys.readouterr()
        ck = load_checkpoint(alone / "checkpoint.pt")
        e = ck.evidence
        assert e.source == source and e.episodes == 60 and e.step == 5000
        state = {x.label: x.state for x in e.edges}
        assert state["x1"] in ("confirmed", "in a confirmed group") and all(state[k] != "confirmed"
                                                                           for k in ("x4", "x5", "u2")), state
        assert main(["evidence", str(alone)]) == 0
        assert f"60 episodes {said}" in capsys.readouterr().out
    from grd_viz.learn.evaluation import collect
    from grd_viz.view.rollout import open_env

    env = open_env(ck)
    a, b = (collect(ck.agent(), env, 3, 5, 1000) for _ in range(2))  # the same seed, the same episodes
    assert a.size == b.size > 0 and np.array_equal(a.act[:a.size], b.act[:b.size])


def test_replayed_episodes_play_the_policys_actions_from_its_other_episodes(evidence_run):
    """Replayed episode i plays closed-loop episode i+1's actions in order, whatever state it
    meets: the same actions on other env seeds, states that differ."""
    from grd_viz.learn.evaluation import REPLAY_SEEDS, collect, replayed
    from grd_viz.learn.runstate import load_checkpoint
    from grd_viz.view.rollout import open_env

    ck = load_checkpoint(evidence_run)
    env = open_env(ck)
    source = collect(ck.agent(), env, 4, 7 + REPLAY_SEEDS, 10_000)
    got = collect(ck.agent(), env, 4, 7, 10_000, actions="replayed")
    other = replayed(source, env, 4, 70, 10_000)  # the same actions from other initial states
    assert got.n_complete == 4 and got.size == source.size  # fixed-length episodes
    T = source.size // 4
    src = source.act[:source.size].reshape(4, T, -1)
    assert np.array_equal(got.act[:got.size].reshape(4, T, -1), np.roll(src, -1, axis=0))
    assert np.array_equal(got.act[:got.size], other.act[:other.size])
    assert not np.array_equal(got.obs[:got.size], other.obs[:other.size])
    with pytest.raises(ValueError, match="actions must be one of"):
        collect(ck.agent(), env, 1, 0, 100, actions="random")


def test_a_run_resumed_without_evidence_keeps_one_history_row_an_evaluation(evidence_run, tmp_path):
    """--resume ... --no-evidence after evaluations with evidence: the new evaluation's row says
    none was taken, and the checkpoint loads and replays."""
    import shutil

    from grd_viz.cli import main
    from grd_viz.learn.runstate import load_checkpoint

    run = tmp_path / "run"
    shutil.copytree(evidence_run.parent, run)
    assert main(["train", "--resume", str(run / "checkpoint.pt"), "--steps", "5100", "--no-evidence",
                 "--no-progress"]) == 0
    ck = load_checkpoint(run / "checkpoint.pt")
    state = ck.history.evidence["state"]
    assert ck.step == 5100 and state.shape == (3, 9) and (state[-1] == ev.NO_EVIDENCE).all() and (state[:2] >= 0).all()
    assert main(["replay", str(run), "--save", str(tmp_path / "r.rrd"), "--max-steps", "3", "--no-render"]) == 0


def test_the_graph_page_shows_the_evidence_table_and_its_history(evidence_run, monkeypatch):
    from pathlib import Path

    from streamlit.testing.v1 import AppTest

    monkeypatch.setenv("GRD_VIZ_FOLDER", str(evidence_run.parent.parent))
    at = AppTest.from_file(str(Path(__file__).resolve().parent.parent / "app" / "dashboard.py"), default_timeout=120)
    at.run()
    at.switch_page("views/graph.py").run()
    assert not at.exception
    table = next(d.value for d in at.dataframe if "effect" in d.value.columns)
    assert len(table) == 9 and set(table["evidence"]) <= set(ev.STATES)
    assert "Detection floor" in " ".join(m.value for m in at.markdown)
    assert any(c.proto.spec and "evidence of each reward edge" in c.proto.spec for c in at.get("plotly_chart"))
