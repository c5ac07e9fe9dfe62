"""What the learned model believes: the dynamics model's predictions, imagined rollouts and
interventions (grd_viz.view.beliefs), in replay and on the command line."""

import numpy as np
import pytest
import torch

from grd_viz.cli import main
from grd_viz.errors import GrdVizError
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.model.networks import MDNDynamics
from grd_viz.store.shipped import MODELS_DIR
from grd_viz.view.beliefs import (
    Edge,
    Edits,
    LearnedModel,
    Setting,
    dynamics_summary,
    imagine,
    parse_edge,
    parse_setting,
)
from grd_viz.view.entities import slug as _slug
from grd_viz.view.rollout import episode

from .rrd_util import read_rrd, scalar_series, vector_series

CHEETAH = MODELS_DIR / "HalfCheetah-grd-s0" / "checkpoint.pt"


@pytest.fixture(scope="module")
def ckpt(tiny_checkpoint):
    return load_checkpoint(tiny_checkpoint)


@pytest.fixture(scope="module")
def data(ckpt):
    return episode(ckpt, seed=2, max_steps=40)


def _agent_with_masks(ckpt):
    """The checkpoint's agent with known greedy masks: s2r keeps x0, x1 and drops the rest; a2r
    keeps u0; s2s keeps the diagonal and 0 -> 1; a2s keeps u0 -> x0."""
    agent = ckpt.agent()
    c = agent.redistributor.causal
    d_s, d_a = c.obs_dim, c.act_dim
    want = {"s2r": torch.zeros(d_s), "a2r": torch.zeros(d_a), "s2s": torch.eye(d_s), "a2s": torch.zeros(d_a, d_s)}
    want["s2r"][:2] = 1
    want["a2r"][0] = 1
    want["s2s"][0, 1] = 1
    want["a2s"][0, 0] = 1
    with torch.no_grad():
        for name, m in want.items():
            logits = getattr(c, name)
            logits[..., 0] = torch.where(m > 0.5, 1.0, -1.0)
            logits[..., 1] = 0.0
    return agent


def test_the_predicted_mean_and_std_are_the_mixtures_computed_by_hand(ckpt, data):
    agent = _agent_with_masks(ckpt)
    model = LearnedModel(agent, ckpt.method)
    pred = model.predict(data.obs, data.action)
    red = agent.redistributor
    g = red.causal.greedy()
    with torch.no_grad():  # the literal Eq. A17 form, then the mixture by hand in numpy
        logit_pi, mu, log_std = (x.double().numpy() for x in red.dynamics.forward_concat(
            torch.as_tensor(data.obs), torch.as_tensor(data.action), g["s2s"], g["a2s"]))
    w = np.exp(logit_pi - logit_pi.max(-1, keepdims=True))
    w /= w.sum(-1, keepdims=True)
    mean = (w * mu).sum(-1)
    second = (w * (np.exp(2 * log_std) + mu ** 2)).sum(-1)
    np.testing.assert_allclose(pred.mean, mean, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(pred.std, np.sqrt(second - mean ** 2), rtol=1e-3, atol=1e-5)
    assert pred.mean.shape == data.next_obs.shape and np.all(pred.upper >= pred.lower)


def test_the_summary_counts_the_actual_values_inside_the_band(ckpt, data):
    model = LearnedModel.of(ckpt)
    rows = dynamics_summary(model, data.obs, data.action, data.next_obs, ckpt.obs_labels)
    pred = model.predict(data.obs, data.action)
    inside = (data.next_obs >= pred.lower) & (data.next_obs <= pred.upper)
    assert [r["dim"] for r in rows] == ckpt.obs_labels
    for j, r in enumerate(rows):
        assert r["inside_band"] == pytest.approx(inside[:, j].mean())
        assert r["rmse"] == pytest.approx(np.sqrt(np.mean((pred.mean[:, j] - data.next_obs[:, j]) ** 2)), rel=1e-6)
        assert np.isfinite(r["nll"])
    red, g = model.red, model.masks  # the NLL is the one the MDN trains with
    with torch.no_grad():
        out = red.dynamics(torch.as_tensor(data.obs), torch.as_tensor(data.action), g["s2s"], g["a2s"])
        want = -MDNDynamics.log_prob(*out, torch.as_tensor(data.next_obs)).double().numpy()
    assert [r["nll"] for r in rows] == pytest.approx(want.mean(0).tolist(), rel=1e-5, abs=1e-6)


def test_cutting_an_edge_that_is_not_kept_or_adding_a_kept_one_changes_nothing(ckpt, data):
    agent = _agent_with_masks(ckpt)
    base = LearnedModel(agent, ckpt.method)
    r0, p0 = base.reward(data.obs, data.action), base.predict(data.obs, data.action)
    for edits in (Edits(cut=[Edge("s2r", 3)]), Edits(cut=[Edge("a2r", 1)]), Edits(cut=[Edge("s2s", 2, 0)]),
                  Edits(cut=[Edge("a2s", 1, 2)]), Edits(add=[Edge("s2r", 0)]), Edits(add=[Edge("s2s", 0, 1)])):
        m = base.edited(edits)
        np.testing.assert_array_equal(m.reward(data.obs, data.action), r0)
        np.testing.assert_array_equal(m.predict(data.obs, data.action).mean, p0.mean)


def test_cutting_a_kept_edge_is_zeroing_that_input_through_the_mask(ckpt, data):
    agent = _agent_with_masks(ckpt)
    base = LearnedModel(agent, ckpt.method)
    red, g = agent.redistributor, agent.redistributor.causal.greedy()
    obs, act = torch.as_tensor(data.obs), torch.as_tensor(data.action)
    # s2r: x1 cut == phi_rew with that mask entry 0 == x1 zeroed under the learned masks
    cut = base.edited(Edits(cut=[Edge("s2r", 1)])).reward(data.obs, data.action)
    s_mask = g["s2r"].clone()
    s_mask[1] = 0
    with torch.no_grad():
        by_mask = red.reward_model(obs, act, s_mask, g["a2r"]).double().numpy()
    np.testing.assert_allclose(cut, by_mask, rtol=0, atol=1e-6)
    zeroed = data.obs.copy()
    zeroed[:, 1] = 0
    np.testing.assert_allclose(cut, base.reward(zeroed, data.action), rtol=0, atol=1e-6)
    assert not np.allclose(cut, base.reward(data.obs, data.action))  # the edge mattered
    np.testing.assert_allclose(cut,
                               base.edited(Edits(settings=[Setting("state", 1, 0.0)])).reward(data.obs, data.action),
                               atol=1e-6)
    # a2r: u0 cut == the action zeroed
    cut_a = base.edited(Edits(cut=[Edge("a2r", 0)])).reward(data.obs, data.action)
    no_act = data.action.copy()
    no_act[:, 0] = 0
    np.testing.assert_allclose(cut_a, base.reward(data.obs, no_act), atol=1e-6)
    # s2s: 0 -> 1 cut changes the prediction of x1 only, as the mask entry set to 0 does
    p0 = base.predict(data.obs, data.action)
    p = base.edited(Edits(cut=[Edge("s2s", 0, 1)])).predict(data.obs, data.action)
    s2s = g["s2s"].clone()
    s2s[0, 1] = 0
    with torch.no_grad():
        lp, mu, _ = red.dynamics(obs, act, s2s, g["a2s"])
        mean = (torch.softmax(lp, -1) * mu).sum(-1).double().numpy()
    np.testing.assert_allclose(p.mean, mean, atol=1e-5)
    others = [j for j in range(data.obs.shape[1]) if j != 1]
    np.testing.assert_array_equal(p.mean[:, others], p0.mean[:, others])
    assert not np.allclose(p.mean[:, 1], p0.mean[:, 1])


def test_a_setting_at_one_step_changes_that_step_only(ckpt, data):
    base = LearnedModel(_agent_with_masks(ckpt), ckpt.method)
    r0 = base.reward(data.obs, data.action)
    r = base.edited(Edits(settings=[Setting("state", 0, 5.0)], at=7)).reward(data.obs, data.action)
    changed = np.flatnonzero(~np.isclose(r, r0))
    assert changed.tolist() == [7]


def test_an_imagined_rollout_of_one_step_is_one_model_step(ckpt, data):
    model = LearnedModel(_agent_with_masks(ckpt), ckpt.method)
    s0 = data.obs[5]
    im = imagine(model, s0, 1, start=5)
    a0 = model.agent.act(s0, deterministic=True)
    np.testing.assert_array_equal(im.obs[0], s0)
    np.testing.assert_allclose(im.obs[1], model.predict(s0[None], a0[None]).mean[0], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(im.action[0], a0)
    np.testing.assert_allclose(im.reward, model.reward(s0[None], a0[None]))
    longer = imagine(model, s0, 4, start=5)  # H steps chain the same step
    np.testing.assert_allclose(longer.obs[1], im.obs[1], rtol=1e-6, atol=1e-6)
    assert longer.obs.shape == (5, s0.shape[0]) and longer.reward.shape == (4,)


def test_edges_and_settings_parse_by_label_or_index_and_name_the_valid_ones():
    ck = load_checkpoint(CHEETAH)
    o, a = ck.obs_labels, ck.act_labels
    assert parse_edge('s2r:"rootx velocity"', o, a) == Edge("s2r", 8)
    assert parse_edge("a2r:ffoot torque", o, a) == Edge("a2r", 5)
    assert parse_edge("s2s:rootx velocity->rootz position", o, a) == Edge("s2s", 8, 0)
    assert parse_edge("a2s:0->3", o, a) == Edge("a2s", 0, 3)
    assert parse_setting("rootx velocity=1.5", o, a) == Setting("state", 8, 1.5)
    assert parse_setting("a:2=-0.3", o, a) == Setting("action", 2, -0.3)
    with pytest.raises(GrdVizError, match="no state dim named 'rootx speed'; the state dims are: rootz position,"):
        parse_edge("s2r:rootx speed", o, a)
    for bad, msg in (("rootx velocity", "write s2r:STATE"), ("s2x:0", "write s2r:STATE"),
                     ("s2s:0", "needs a target"), ("s2r:0->1", "has no target"), ("a2r:9", "out of range: 0..5")):
        with pytest.raises(GrdVizError, match=msg):
            parse_edge(bad, o, a)
    for bad, msg in (("rootx velocity", "LABEL=VALUE"), ("rootx velocity=fast", "not a number"),
                     ("knee=1", "no state dim or action named 'knee'"), ("rootx velocity=inf", "finite")):
        with pytest.raises(GrdVizError, match=msg):
            parse_setting(bad, o, a)


def test_replay_logs_predictions_imagination_and_the_edited_reward(tmp_path, capsys):
    rrd = tmp_path / "r.rrd"
    steps, horizon = 60, 25
    assert main(["replay", str(CHEETAH), "--no-render", "--no-progress", "--max-steps", str(steps), "--save", str(rrd),
                 "--dynamics", "--imagine", str(horizon), "--cut", "s2r:rootx velocity", "--cut", "s2s:0->0"]) == 0
    out = capsys.readouterr().out
    assert "inside mean ± 2 std" in out
    assert "edited (cut s2r:rootx velocity; cut s2s:rootz position->rootz position)" in out
    logged = read_rrd(rrd)
    ck = load_checkpoint(CHEETAH)
    data = episode(ck, seed=0, max_steps=steps)
    model = LearnedModel.of(ck)
    pred = model.predict(data.obs, data.action)
    edits = Edits(cut=[Edge("s2r", 8), Edge("s2s", 0, 0)])
    edited = model.edited(edits)
    for j, label in enumerate(ck.obs_labels):
        rows = vector_series(logged[f"/dynamics/{_slug(label)}/ep0"])
        assert [t for t, _ in rows] == list(range(steps))
        v = np.array([r for _, r in rows])  # actual, mean, lower, upper, imagined, edited
        assert v.shape == (steps, 6)
        np.testing.assert_allclose(v[:, 0], data.next_obs[:, j], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(v[:, 1], pred.mean[:, j], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(v[:, 2:4], np.stack([pred.lower[:, j], pred.upper[:, j]], 1), rtol=1e-4, atol=1e-4)
        # each imagined segment starts from the real state: its first step is the one-step prediction
        np.testing.assert_allclose(v[::horizon, 4], pred.mean[::horizon, j], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(v[:, 5], edited.predict(data.obs, data.action).mean[:, j], rtol=1e-4, atol=1e-4)
    r_edit = [x for _, x in scalar_series(logged["/reward/ep0/edited"])]
    np.testing.assert_allclose(r_edit, edited.reward(data.obs, data.action), rtol=1e-4, atol=1e-4)
    assert not np.allclose(r_edit, data.redistributed)  # rootx velocity is a kept parent
    im = imagine(model, data.obs[25], horizon, start=25)
    r_both = np.array([x for _, x in vector_series(logged["/imagination/reward/ep0"])])
    np.testing.assert_allclose(r_both[:, 0], data.redistributed, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(r_both[25:50, 1], im.reward, rtol=1e-4, atol=1e-4)
    text = logged["/dynamics/summary"][-1]["TextDocument:text"]
    assert "| rootx velocity |" in str(text)


@pytest.mark.parametrize("extra, message", [
    (["--cut", "s2r:rootx speed"], "--cut: no state dim named 'rootx speed'; the state dims are: rootz position"),
    (["--add", "s2s:1"], "--add 's2s:1': a s2s edge needs a target"),
    (["--set", "rootx velocity"], "--set 'rootx velocity': write LABEL=VALUE"),
    (["--at", "3"], "--at T applies --set"),
    (["--imagine", "-1"], "--imagine"),
])
def test_replay_refuses_bad_edits_in_one_line(tmp_path, capsys, extra, message):
    try:
        code = main(["replay", str(CHEETAH), "--no-render", "--save", str(tmp_path / "r.rrd"), *extra])
    except SystemExit as e:  # argparse's own refusals
        code = e.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "r.rrd").exists()


def test_edits_need_a_checkpoint_with_a_graph(tmp_path, capsys):
    rrd_ckpt = MODELS_DIR / "HalfCheetah-rrd-unbiased-s1" / "checkpoint.pt"
    assert main(["replay", str(rrd_ckpt), "--no-render", "--save", str(tmp_path / "r.rrd"), "--cut", "s2r:0"]) == 2
    assert "learns no causal graph" in capsys.readouterr().err
    with pytest.raises(GrdVizError, match="learns no causal graph nor dynamics model"):
        LearnedModel.of(load_checkpoint(rrd_ckpt))


def test_a_cut_of_an_edge_the_model_dropped_is_said_to_change_nothing(tmp_path, capsys):
    ck = load_checkpoint(CHEETAH)
    dropped = ck.obs_labels[int(np.flatnonzero(ck.masks["greedy"]["s2r"].numpy() < 0.5)[0])]
    assert main(["replay", str(CHEETAH), "--no-render", "--no-progress", "--max-steps", "5", "--save",
                 str(tmp_path / "r.rrd"), "--cut", f"s2r:{dropped}"]) == 0
    assert "the edge is not kept by the model, so this changes nothing" in capsys.readouterr().err
