from pathlib import Path

import numpy as np
import pytest

from grd_viz.learn.runstate import load_checkpoint
from grd_viz.model.causal import structure_scores
from grd_viz.store.shipped import MODELS_DIR, default_checkpoint

SHIPPED = sorted(MODELS_DIR.glob("**/checkpoint.pt"))


def test_there_is_a_default_model():
    assert default_checkpoint().exists()


@pytest.mark.parametrize("path", SHIPPED, ids=[str(p.relative_to(MODELS_DIR)) for p in SHIPPED])
def test_every_shipped_checkpoint_loads_and_is_small(path: Path):
    ckpt = load_checkpoint(path)
    assert path.stat().st_size < 20 * 2 ** 20
    assert (path.parent / "metrics.jsonl").exists()
    truth = ckpt.env.true_masks
    if truth is not None and ckpt.masks is not None:  # a baseline learns no masks to score
        learned = {k: v.numpy() for k, v in ckpt.masks["greedy"].items()}
        scores = structure_scores(learned, truth)
        if "s2s" in truth:
            # the synthetic models keep every true reward parent and find the dynamics' structure;
            # their masks may keep more; the evidence they carry confirms no non-parent, and confirms
            # each true parent or leaves it undecided (u0's cost is weak once the policy holds u0
            # near 0.5), never calls one negligible
            assert scores["s2r"]["recall"] == 1.0 and scores["a2r"]["recall"] == 1.0, scores
            assert scores["s2s"]["f1"] >= 0.9, scores
            ev = ckpt.evidence
            assert ev is not None and ev.step == ckpt.step
            for kind, key in (("state", "s2r"), ("action", "a2r")):
                confirmed, true = ev.decided(kind).astype(bool), np.asarray(truth[key], bool)
                assert not (confirmed & ~true).any(), (kind, ev.states(kind))
                assert all(s != "negligible" for s, t in zip(ev.states(kind), true) if t), (kind, ev.states(kind))
            assert {"x1", "x3"} <= {e.label for e in ev.edges if e.state == "confirmed"}, ev.states("state")
        else:  # a MuJoCo task's label truth (reward parents only): every labelled parent is kept
            assert scores["s2r"]["recall"] == 1.0 and scores["a2r"]["recall"] == 1.0, scores


CHEETAH = MODELS_DIR / "HalfCheetah-grd-s0" / "checkpoint.pt"


def _replayed(ckpt: Path, steps: int, rrd: Path) -> tuple[int, int]:
    """(redistributed rewards, camera frames) of ``steps`` replayed steps saved to ``rrd``."""
    from grd_viz.cli import main

    from .rrd_util import read_rrd, scalar_series

    assert main(["replay", str(ckpt), "--save", str(rrd), "--max-steps", str(steps), "--width", "64", "--height",
                 "48"]) == 0
    ents = read_rrd(rrd)
    return len(scalar_series(ents["/reward/ep0/redistributed"])), sum(1 for r in ents["/camera"] if not r["_static"])


@pytest.mark.skipif(not CHEETAH.exists(), reason="no shipped HalfCheetah model in this checkout")
def test_the_shipped_halfcheetah_model_replays(tmp_path):
    assert _replayed(CHEETAH, 5, tmp_path / "r.rrd") == (5, 5)


def _last_metrics_step(path: Path) -> int:
    import json
    lines = (path.parent / "metrics.jsonl").read_text().splitlines()
    return max(json.loads(line).get("step", 0) for line in lines if line.strip())


@pytest.mark.skipif(not CHEETAH.exists(), reason="no shipped HalfCheetah model in this checkout")
def test_the_shipped_halfcheetah_models_are_the_ones_the_readme_describes():
    grd = load_checkpoint(CHEETAH)
    assert grd.method == "grd" and grd.env.id == "HalfCheetah-v5" and grd.step >= 200_000
    assert int(grd.history.step[-1]) == grd.step  # evaluated at its last step
    rrd = load_checkpoint(MODELS_DIR / "HalfCheetah-rrd-unbiased-s1" / "checkpoint.pt")
    assert rrd.method == "rrd-unbiased" and rrd.masks is None and rrd.step >= 100_000
    for ckpt in (grd, rrd):  # the metrics beside each checkpoint are its own, up to its step
        assert _last_metrics_step(ckpt.path) == ckpt.step


ANT = MODELS_DIR / "Ant-grd-s0" / "checkpoint.pt"
ANT_RRD = MODELS_DIR / "Ant-rrd-unbiased-s1" / "checkpoint.pt"


@pytest.mark.skipif(not ANT_RRD.exists(), reason="no shipped Ant baseline in this checkout")
def test_the_ant_baseline_is_rrd_unbiased_at_the_steps_of_the_grd_model():
    grd, rrd = load_checkpoint(ANT), load_checkpoint(ANT_RRD)
    assert rrd.method == "rrd-unbiased" and rrd.config.seed == 1 and rrd.masks is None
    assert rrd.env.id == grd.env.id and rrd.env.kwargs == grd.env.kwargs and rrd.step == grd.step
    assert _last_metrics_step(rrd.path) == rrd.step


@pytest.mark.skipif(not ANT.exists(), reason="no shipped Ant model in this checkout")
def test_the_shipped_ant_model_replays_with_frames_and_its_graph_reads_ants_labels(tmp_path):
    """The paper's task: Ant-v5 without contact forces in the observation (the paper's MuJoCo
    reported zeros), 50 replayed steps with their frames, and every node of its graph named by
    what that dimension of Ant is."""
    import gymnasium as gym

    from grd_viz.envs.labels import action_labels, observation_labels
    from grd_viz.view.graph import MaskSet, unrolled_graph

    ck = load_checkpoint(ANT)
    assert ck.method == "grd" and ck.env.id == "Ant-v5" and ck.step >= 200_000
    assert ck.env.kwargs.get("include_cfrc_ext_in_observation") is False
    env = gym.make("Ant-v5", include_cfrc_ext_in_observation=False)
    assert ck.obs_labels == observation_labels(env) and ck.act_labels == action_labels(env)
    env.close()
    g = unrolled_graph(MaskSet.from_checkpoint(ck), slices=2)
    names = {d["label"] for _, d in g.nodes(data=True) if d["kind"] in ("state", "action")}
    assert names and names <= set(ck.obs_labels) | set(ck.act_labels)
    assert _replayed(ANT, 50, tmp_path / "ant.rrd") == (50, 50)


@pytest.mark.skipif(not ANT.exists(), reason="no shipped Ant model in this checkout")
def test_the_dashboard_of_the_shipped_models_lists_ant_and_draws_its_graph(monkeypatch):
    """``grd-viz dashboard`` with no folder opens the shipped models: Ant is on the Runs page with its
    reward parents, and its Graph page draws Ant's labels."""
    import json

    from streamlit.testing.v1 import AppTest

    monkeypatch.setenv("GRD_VIZ_FOLDER", str(MODELS_DIR))
    at = AppTest.from_file(str(Path(__file__).resolve().parent.parent / "app" / "dashboard.py"), default_timeout=180)
    at.run()
    assert not at.exception
    good = at.dataframe[0].value
    row = good[good["checkpoint"] == "Ant-grd-s0/checkpoint.pt"]
    assert len(row) == 1 and row["method"].iloc[0] == "grd" and int(row["steps"].iloc[0]) >= 200_000
    at.selectbox(key="runs_choice").set_value(str(ANT)).run()
    at.switch_page("views/graph.py").run()
    assert not at.exception
    spec = json.dumps(json.loads(at.get("plotly_chart")[0].proto.spec))
    assert "Ant-v5" in spec and "root x velocity" in spec
    # the Compare page sets the RRD baseline on Ant beside it
    at.switch_page("views/compare.py").run()
    assert not at.exception
    if ANT_RRD.exists():
        assert [Path(o).parent.name for o in at.selectbox(key="cmp_b").options] == ["Ant-rrd-unbiased-s1"]
