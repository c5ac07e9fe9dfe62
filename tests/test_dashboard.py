"""The Streamlit dashboard: every page through AppTest on a folder of small checkpoints written
here (two GRD runs, an RRD run, a corrupt file, a checkpoint of an env that is not installed),
the bad folders, and one real browser test (Debian's chromium through Playwright)."""

import json
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pandas as pd
import pytest
import torch

from grd_viz.learn.runstate import load_checkpoint
from grd_viz.learn.trainer import train
from grd_viz.store.checkpoint import save_atomic

from .conftest import tiny_config

APP = str(Path(__file__).resolve().parent.parent / "app" / "dashboard.py")


@pytest.fixture(scope="module")
def folder(tmp_path_factory, tiny_checkpoint):
    root = tmp_path_factory.mktemp("models")
    shutil.copytree(Path(tiny_checkpoint).parent, root / "syn-grd-s0")
    train(tiny_config(root, seed=1, out=str(root / "syn-grd-s1")))
    train(tiny_config(root, method="rrd", steps=300, eval_every=300, checkpoint_every=300,
                      out=str(root / "syn-rrd-s0")))
    (root / "broken").mkdir()
    (root / "broken" / "checkpoint.pt").write_bytes(b"definitely not a checkpoint")
    data = torch.load(tiny_checkpoint, weights_only=True)
    data["env"]["id"] = "nosuchmodule:Nope-v0"
    data["config"]["env"] = "nosuchmodule:Nope-v0"
    save_atomic(data, root / "elsewhere" / "checkpoint.pt")
    return root


def app(folder, monkeypatch):
    from streamlit.testing.v1 import AppTest

    monkeypatch.setenv("GRD_VIZ_FOLDER", str(folder))
    at = AppTest.from_file(APP, default_timeout=120)
    at.run()
    assert not at.exception
    return at


def choose(at, name: str):
    """Pick the run folder ``name`` in the sidebar (by its real path: AppTest's options are labels)."""
    root = Path(at.session_state["chosen"]).parent.parent
    at.sidebar.selectbox(key="chosen_widget").set_value(str(root / name / "checkpoint.pt")).run()
    assert not at.exception and at.session_state["chosen"] == str(root / name / "checkpoint.pt")
    return at


def drawn_edges(at) -> int:
    spec = json.loads(at.get("plotly_chart")[0].proto.spec)
    return sum(1 for a in spec["layout"].get("annotations", []) if "->" in a.get("name", ""))


def test_runs_lists_every_file_and_the_reasons_of_unreadable_ones(folder, monkeypatch):
    at = app(folder, monkeypatch)
    tables = at.dataframe
    good, bad = tables[0].value, tables[1].value
    assert len(good) == 4 and len(bad) == 1  # syn-grd-s0, syn-grd-s1, syn-rrd-s0, elsewhere; broken
    assert set(good["method"]) == {"grd", "rrd"} and list(good.columns[:5]) == ["run", "method", "steps", "return",
                                                                                 "parents"]
    assert "not a torch file" in bad["reason"][0] or "truncated" in bad["reason"][0]
    # paths relative to the folder, the parents by name (null for RRD), the checkpoint's own time
    assert set(good["checkpoint"]) == {f"{d}/checkpoint.pt" for d in ("syn-grd-s0", "syn-grd-s1", "syn-rrd-s0",
                                                                      "elsewhere")}
    by = {c: r for c, r in zip(good["checkpoint"], good.to_dict("records"))}
    ck = load_checkpoint(folder / "syn-grd-s0" / "checkpoint.pt")
    s_par, a_par = ck.reward_parents()
    assert by["syn-grd-s0/checkpoint.pt"]["parents"] == f"{len(s_par)} + {len(a_par)}"
    assert by["syn-grd-s0/checkpoint.pt"]["run"] == "syn-grd-s0"
    assert pd.isna(by["syn-rrd-s0/checkpoint.pt"]["parents"])  # null: RRD has no masks
    assert by["syn-grd-s0/checkpoint.pt"]["written (UTC)"] == ck.created.replace("T", " ")[:16]
    assert len(at.sidebar.selectbox(key="chosen_widget").options) == 4
    # a checkpoint opened here stays chosen on the other pages
    pick = str(folder / "syn-grd-s1" / "checkpoint.pt")
    at.selectbox(key="runs_choice").set_value(pick).run()
    at.switch_page("views/graph.py").run()
    assert not at.exception and at.session_state["chosen"] == pick
    assert "step 400" in json.loads(at.get("plotly_chart")[0].proto.spec)["layout"]["title"]["text"]


def test_graph_page_widgets_threshold_changes_the_drawn_edges_and_choice_persists(folder, monkeypatch):
    at = choose(app(folder, monkeypatch), "syn-grd-s0")
    at.switch_page("views/graph.py").run()
    assert not at.exception
    assert at.slider(key="graph_k").value == 2 and at.multiselect(key="graph_masks").value
    greedy = drawn_edges(at)
    at.radio(key="graph_view").set_value("the full graph").run()
    greedy = drawn_edges(at)
    at.checkbox(key="graph_greedy").uncheck().run()
    at.slider(key="graph_threshold").set_value(0.0).run()
    every = drawn_edges(at)
    at.slider(key="graph_threshold").set_value(0.99).run()
    few = drawn_edges(at)
    assert every > greedy > few >= 0 and every == 2 * (6 + 3) + 1 * (36 + 18)  # K=2: every possible edge
    assert at.get("download_button")  # HTML, GraphML, JSON
    at.switch_page("views/masks.py").run()
    assert at.session_state["chosen"].endswith("syn-grd-s0/checkpoint.pt")  # stays chosen across pages


def test_masks_page_heatmaps_evolution_and_history_slider(folder, monkeypatch):
    at = choose(app(folder, monkeypatch), "syn-grd-s0")
    at.switch_page("views/masks.py").run()
    assert not at.exception and len(at.get("plotly_chart")) == 3
    at.select_slider(key="history_step").set_value(200).run()
    assert not at.exception and "step 200" in at.get("plotly_chart")[2].proto.spec
    kinds = lambda: {t.get("type") for t in json.loads(at.get("plotly_chart")[1].proto.spec)["data"]}  # noqa: E731
    assert at.radio(key="evo_style").value == "heatmap" and kinds() == {"heatmap"}  # the default: 17 lines do not read
    at.radio(key="evo_style").set_value("lines").run()
    assert "heatmap" not in kinds()


def test_rewards_page_figure_a1_and_a_missing_env(folder, monkeypatch):
    at = choose(app(folder, monkeypatch), "syn-grd-s0")
    at.switch_page("views/rewards.py").run()
    assert not at.exception
    spec = json.loads(at.get("plotly_chart")[0].proto.spec)
    names = [t["name"] for t in spec["data"]]
    assert names[0] == "grounded r_t (env, dense)" and names[1].startswith("redistributed r~_t (corr ")
    assert len(at.metric) == 4 and "grd-viz replay" in at.code[0].value
    choose(at, "elsewhere").switch_page("views/rewards.py").run()
    assert not at.exception and "Rollouts are disabled" in at.warning[0].value
    at.switch_page("views/graph.py").run()  # its graph still shows
    assert not at.exception and drawn_edges(at) > 0


def test_rewards_page_draws_other_methods_on_the_same_episode(folder, monkeypatch):
    """GRD and RRD compared on one episode: RRD's reward model scores GRD's rollout."""
    from grd_viz.learn.runstate import load_checkpoint
    from grd_viz.view.rollout import episode

    at = choose(app(folder, monkeypatch), "syn-grd-s0")
    at.switch_page("views/rewards.py").run()
    pick = at.multiselect(key="rw_compare")
    assert len(pick.options) == 2  # syn-grd-s1 and syn-rrd-s0; not the broken or foreign-env files
    rrd = str(folder / "syn-rrd-s0" / "checkpoint.pt")
    pick.set_value([rrd]).run()
    assert not at.exception
    spec = json.loads(at.get("plotly_chart")[0].proto.spec)
    extra = [t for t in spec["data"] if t["name"].startswith("redistributed: rrd")]
    assert len(extra) == 1
    # the drawn values are RRD's reward model on GRD's episode (seed 0)
    data = episode(load_checkpoint(folder / "syn-grd-s0" / "checkpoint.pt"), 0, 1000)
    want = load_checkpoint(rrd).agent().predicted_reward(data.obs, data.action, data.next_obs)
    assert extra[0]["y"] == pytest.approx(want.tolist(), rel=1e-5, abs=1e-6)
    table = at.dataframe[0].value
    assert list(table["reward model"]) == [extra[0]["name"].removeprefix("redistributed: ").rsplit(" (corr ", 1)[0]]
    assert table["corr(r~, r)"].notna().all()


def _values(y) -> list[float]:
    """A plotly trace's values: a list, or numpy's base64 form ({"dtype", "bdata"})."""
    import base64

    import numpy as np

    if isinstance(y, dict):
        return np.frombuffer(base64.b64decode(y["bdata"]), dtype=y["dtype"]).tolist()
    return list(y)


def test_dynamics_page_predictions_fit_and_an_imagined_rollout(folder, monkeypatch):
    from grd_viz.view.beliefs import LearnedModel
    from grd_viz.view.rollout import episode

    at = choose(app(folder, monkeypatch), "syn-grd-s0")
    at.switch_page("views/dynamics.py").run()
    assert not at.exception
    ckpt = load_checkpoint(folder / "syn-grd-s0" / "checkpoint.pt")
    charts = [json.loads(c.proto.spec) for c in at.get("plotly_chart")]
    assert len(charts) == 2
    data = episode(ckpt, 0, 1000)
    pred = LearnedModel.of(ckpt).predict(data.obs, data.action)
    dims = at.multiselect(key="dyn_dims").value
    drawn = [t for t in charts[0]["data"] if t.get("legendgroup") == "pred"]  # one per dim, the first in the legend
    assert len(drawn) == len(dims) >= 1 and [t.get("showlegend") for t in drawn][0] is not False
    assert _values(drawn[0]["y"]) == pytest.approx(pred.mean[:, dims[0]].tolist(), rel=1e-5, abs=1e-6)
    table = at.dataframe[0].value
    assert list(table["state dim"]) == ckpt.obs_labels
    at.slider(key="dyn_h").set_value(0).run()  # imagination off: no imagined trace
    assert not any("imagined" in t["name"] for t in json.loads(at.get("plotly_chart")[0].proto.spec)["data"]
                   if "name" in t)
    at.slider(key="dyn_ih").set_value(1).run()
    assert not at.exception and "Over the 1 steps" in at.caption[-1].value


def test_whatif_page_a_cut_edge_and_a_held_input_change_r(folder, monkeypatch):
    from grd_viz.view.beliefs import Edits, LearnedModel, Setting, parse_edge
    from grd_viz.view.rollout import episode

    at = choose(app(folder, monkeypatch), "syn-grd-s0")
    at.switch_page("views/whatif.py").run()
    assert not at.exception and "Choose an edge" in at.info[0].value
    ckpt = load_checkpoint(folder / "syn-grd-s0" / "checkpoint.pt")
    model = LearnedModel.of(ckpt)
    data = episode(ckpt, 0, 1000)
    cut = at.multiselect(key="wi_cut")
    first = cut.options[0]
    assert first.startswith("s2r: ") or first.startswith("a2r: ")  # the reward's parents first
    cut.select(first).run()
    assert not at.exception
    edge = parse_edge(first.replace(": ", ":", 1).replace(" → ", "->"), ckpt.obs_labels, ckpt.act_labels)
    assert edge.label(ckpt.obs_labels, ckpt.act_labels) == first.replace(": ", ":", 1)
    want = model.edited(Edits(cut=[edge])).reward(data.obs, data.action).sum()
    sums = [m for m in at.metric if m.label == "sum of r~"]
    assert float(sums[0].value) == pytest.approx(want, abs=0.01)
    cut.unselect(first).run()
    at.checkbox(key="wi_hold").check().run()
    at.radio(key="wi_every").set_value("every step").run()
    slider = at.slider(key="wi_value")
    value = round(slider.min + 0.8 * (slider.max - slider.min), 2)  # inside the range the page offers
    slider.set_value(value).run()
    assert not at.exception and at.slider(key="wi_value").value == pytest.approx(value)
    kind, idx = at.selectbox(key="wi_input").value
    want = model.edited(Edits(settings=[Setting(kind, idx, value)])).reward(data.obs, data.action).sum()
    sums = [m for m in at.metric if m.label == "sum of r~"]
    assert float(sums[0].value) == pytest.approx(want, abs=0.01)
    assert "--set" in at.code[0].value


def test_methods_without_masks_say_so(folder, monkeypatch):
    at = choose(app(folder, monkeypatch), "syn-rrd-s0")
    at.switch_page("views/graph.py").run()
    assert not at.exception and "learns no causal masks" in at.info[0].value
    for page in ("dynamics", "whatif"):
        at.switch_page(f"views/{page}.py").run()
        assert not at.exception and "learns no causal graph nor dynamics model" in at.info[0].value
    at.switch_page("views/rewards.py").run()
    assert not at.exception and len(at.get("plotly_chart")) >= 1


def test_a_run_that_starts_writing_shows_up_without_restarting(folder, monkeypatch, tmp_path):
    at = app(folder, monkeypatch)
    at.switch_page("views/training.py").run()
    before = at.multiselect(key="tr_runs").options
    live = folder / "live-run"
    live.mkdir(exist_ok=True)
    (live / "metrics.jsonl").write_text(json.dumps({"kind": "eval", "step": 100, "eval_return": 1.0}) + "\n"
                                        + '{"kind": "train", "st')  # a half-written last line
    at.run()
    assert not at.exception
    options = at.multiselect(key="tr_runs").options  # shown relative to the folder
    assert "live-run" in options and "live-run" not in before
    at.multiselect(key="tr_runs").set_value([str(live)]).run()
    assert not at.exception and "1 records" in at.caption[0].value
    shutil.rmtree(live)


def test_compare_and_training_pages(folder, monkeypatch):
    at = choose(app(folder, monkeypatch), "syn-grd-s0")
    at.switch_page("views/compare.py").run()
    assert not at.exception
    assert at.selectbox(key="cmp_b").value.endswith("checkpoint.pt")
    assert len(at.get("plotly_chart")) == 3 and any("Graph diff" in s.value for s in at.subheader)  # return, corr, diff
    assert len(at.get("download_button")) == 1 and "kept" in " ".join(map(str, at.dataframe[0].value.values.ravel()))
    at.switch_page("views/training.py").run()
    assert not at.exception
    figs = {json.loads(c.proto.spec)["layout"]["title"]["text"].replace("<br>", " "): json.loads(c.proto.spec)
            for c in at.get("plotly_chart")}
    # one chart per scalar or group: the actor loss (negative, large) never shares L_rew's axis
    assert {"L_rew", "L_dyn", "SAC actor loss", "SAC temperature alpha", "Kept edges per mask",
            "Steps per second (intervals that updated)", "MSE of r~ at each evaluation"} <= set(figs)
    assert len(at.get("download_button")) == len(figs)  # each chart's data as CSV
    y = [v for v in figs["L_rew"]["data"][0]["y"] if v]
    spans = max(y) / min(y) >= 10  # a log axis where the values span a decade
    assert figs["L_rew"]["layout"]["yaxis"]["type"] == ("log" if spans else "linear")
    assert figs["SAC actor loss"]["layout"]["yaxis"]["type"] == "linear"
    assert len([t for t in figs["L_rew"]["data"] if t.get("showlegend") is not False]) == 1  # smoothed over the raw
    at.toggle(key="tr_log").set_value(False).run()
    figs = {(spec := json.loads(c.proto.spec))["layout"]["title"]["text"]: spec for c in at.get("plotly_chart")}
    assert figs["L_rew"]["layout"]["yaxis"]["type"] == "linear"
    runs = at.multiselect(key="tr_runs")  # overlaid runs: one line per run and scalar
    runs.set_value([str(folder / "syn-grd-s0"), str(folder / "syn-grd-s1")]).run()
    figs = {(spec := json.loads(c.proto.spec))["layout"]["title"]["text"]: spec for c in at.get("plotly_chart")}
    assert len([t for t in figs["L_dyn"]["data"] if t.get("showlegend") is not False]) == 2


@pytest.mark.parametrize("kind", ["empty", "missing"])
def test_bad_folders_show_a_message_and_no_exception(tmp_path, monkeypatch, kind):
    target = tmp_path / "empty" if kind == "empty" else tmp_path / "nope"
    if kind == "empty":
        target.mkdir()
    at = app(target, monkeypatch)
    msgs = [m.value for m in (*at.info, *at.warning)]
    assert any(("No checkpoints" in m) if kind == "empty" else ("no such folder" in m) for m in msgs), msgs
    for page in ("graph", "masks", "rewards", "dynamics", "whatif", "compare", "sweep", "training"):
        at.switch_page(f"views/{page}.py").run()
        assert not at.exception, page


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_dashboard_in_a_real_browser(folder, tmp_path, chromium):
    from playwright.sync_api import sync_playwright

    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "grd_viz.cli", "dashboard", str(folder), "--port", str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(120):
            try:
                if urllib.request.urlopen(f"http://127.0.0.1:{port}/_stcore/health", timeout=1).read() == b"ok":
                    break
            except OSError:
                time.sleep(0.5)
        else:
            pytest.fail("the dashboard did not answer its health check")
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu"])
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(f"http://127.0.0.1:{port}/graph")
            page.wait_for_selector(".js-plotly-plot .main-svg", timeout=90_000)
            page.wait_for_timeout(1000)
            html = page.content()
            for label in ("x0", "x1", "u0", "reward"):
                assert label in html
            page.screenshot(path=str(tmp_path / "graph.png"))
            browser.close()
        assert (tmp_path / "graph.png").stat().st_size > 10_000
    finally:
        proc.terminate()
        proc.wait(10)


def test_the_chosen_checkpoint_is_in_the_url(folder, monkeypatch):
    """A reload or a shared link (?ckpt=<path under the folder>) opens the same checkpoint."""
    at = choose(app(folder, monkeypatch), "syn-grd-s1")
    assert at.query_params["ckpt"] == "syn-grd-s1/checkpoint.pt"
    from streamlit.testing.v1 import AppTest

    fresh = AppTest.from_file(APP, default_timeout=120)
    fresh.query_params["ckpt"] = "syn-rrd-s0/checkpoint.pt"
    fresh.run()
    assert not fresh.exception and fresh.session_state["chosen"] == str(folder / "syn-rrd-s0" / "checkpoint.pt")
    fresh = AppTest.from_file(APP, default_timeout=120)
    fresh.query_params["ckpt"] = "../../etc/passwd"  # not a checkpoint of the folder: the default
    fresh.run()
    assert not fresh.exception and fresh.session_state["chosen"].startswith(str(folder))


@pytest.fixture(scope="module")
def sweep_folder(folder, tmp_path_factory):
    """A sweep's folder as grd-viz sweep leaves it: its manifest and one run folder per trial
    (here copies of the module's runs: GRD seeds 0 and 1, RRD seed 0)."""
    from grd_viz.sweep.spec import FORMAT

    root = tmp_path_factory.mktemp("sweeps")
    out = root / "demo"
    trials = []
    for src, method, seed in (("syn-grd-s0", "grd", 0), ("syn-grd-s1", "grd", 1), ("syn-rrd-s0", "rrd", 0)):
        name = f"grd_viz_CausalChain-v0-{method}-s{seed}"
        shutil.copytree(folder / src, out / name)
        steps = load_checkpoint(out / name / "checkpoint.pt").step
        trials.append({"name": name, "env": "grd_viz/CausalChain-v0", "method": method, "seed": seed, "point": {},
                       "group": f"grd_viz_CausalChain-v0-{method}", "steps": steps})
    (out / "sweep.json").write_text(json.dumps({"format": FORMAT, "version": 1, "trials": trials}))
    return root


def test_sweep_page_curves_over_seeds_final_table_and_edge_agreement(sweep_folder, monkeypatch):
    import numpy as np

    from grd_viz.sweep import results

    at = app(sweep_folder, monkeypatch)
    at.switch_page("views/sweep.py").run()
    assert not at.exception
    charts = [json.loads(c.proto.spec) for c in at.get("plotly_chart")]
    assert len(charts) == 2
    means = [t for t in charts[0]["data"] if t.get("showlegend") is not False]
    assert sorted(t["name"] for t in means) == ["grd (seeds: 2)", "rrd (seeds: 1)"]
    res = results.load(sweep_folder / "demo")
    grd = results.curves(res.groups()["grd_viz_CausalChain-v0-grd"])
    drawn = next(t for t in means if t["name"].startswith("grd "))
    assert _values(drawn["y"]) == pytest.approx(grd["mean"].tolist())
    table = at.dataframe[0].value
    assert list(table["seeds finished"]) == ["2 of 2", "1 of 1"]
    finals = [t.evals[-1]["eval_return"] for t in res.groups()["grd_viz_CausalChain-v0-grd"]]
    assert table["final return (mean ± std)"][0] == f"{np.mean(finals):.1f} ± {np.std(finals):.1f}"
    heat = charts[1]["data"][0]
    assert heat["y"] == ["grd<br>2 seeds"]  # RRD learns no masks
    want = np.mean([np.concatenate([t.checkpoint.masks["greedy"]["s2r"].numpy(),
                                    t.checkpoint.masks["greedy"]["a2r"].numpy()]) > 0.5
                    for t in res.groups()["grd_viz_CausalChain-v0-grd"]], axis=0)
    z = heat["z"]
    z = np.frombuffer(__import__("base64").b64decode(z["bdata"]), dtype=z["dtype"]) if isinstance(z, dict) else z
    assert np.ravel(z).tolist() == pytest.approx(want.tolist())


def test_sweep_page_draws_how_often_the_evidence_confirms_each_edge(monkeypatch):
    """The shipped sweep's trials carry evidence: a second agreement heatmap holds, per group, the
    share of seeds whose evidence confirms each edge."""
    import numpy as np

    from grd_viz.store.shipped import MODELS_DIR
    from grd_viz.sweep import results

    demo = MODELS_DIR / "sweep-demo"
    at = app(demo, monkeypatch)
    at.switch_page("views/sweep.py").run()
    assert not at.exception
    charts = [json.loads(c.proto.spec) for c in at.get("plotly_chart")]
    assert len(charts) == 3 and "confirmed by the evidence" in charts[2]["layout"]["title"]["text"]
    res = results.load(demo)
    env = res.trials[0].env
    names, labels, frac, counts = results.edge_agreement(res, env, by="evidence")
    want = [np.mean([np.concatenate([t.checkpoint.evidence.decided("state"), t.checkpoint.evidence.decided("action")])
                     for t in trials], axis=0) for trials in res.groups(env).values()]
    assert frac.ravel().tolist() == pytest.approx(np.ravel(want).tolist()) and counts == [3, 3]
    z = charts[2]["data"][0]["z"]
    z = np.frombuffer(__import__("base64").b64decode(z["bdata"]), dtype=z["dtype"]) if isinstance(z, dict) else z
    assert np.ravel(z).tolist() == pytest.approx(frac.ravel().tolist())


def test_sweep_page_without_a_sweep_says_how_to_make_one(folder, monkeypatch):
    at = app(folder, monkeypatch)
    at.switch_page("views/sweep.py").run()
    assert not at.exception and "grd-viz sweep" in at.info[0].value


def test_a_checkpoint_opened_on_the_runs_page_is_the_sidebars_too(folder, monkeypatch):
    """One checkpoint everywhere: the Runs page's picker moves the sidebar's choice with it, so no
    page draws one checkpoint under another's label."""
    at = app(folder, monkeypatch)
    other = str(folder / "syn-grd-s1" / "checkpoint.pt")
    assert at.session_state["chosen"] != other
    at.selectbox(key="runs_choice").set_value(other).run()
    assert not at.exception and at.session_state["chosen"] == other
    assert at.sidebar.selectbox(key="chosen_widget").value == other
    at.switch_page("views/graph.py").run()
    assert not at.exception and at.sidebar.selectbox(key="chosen_widget").value == other


def test_a_link_to_a_checkpoint_that_is_not_there_says_so(folder, monkeypatch):
    from streamlit.testing.v1 import AppTest

    monkeypatch.setenv("GRD_VIZ_FOLDER", str(folder))
    at = AppTest.from_file(APP, default_timeout=120)
    at.query_params["ckpt"] = "no-such-run/checkpoint.pt"
    at.run()
    assert not at.exception
    said = " ".join(w.value for w in at.sidebar.warning)
    assert "no-such-run/checkpoint.pt" in said and "instead" in said


def test_whatif_typing_a_label_never_selects_every_match(folder, monkeypatch):
    """Streamlit's multiselect offers 'Select all N matches' on Enter; the edge pickers do not."""
    at = choose(app(folder, monkeypatch), "syn-grd-s0")
    at.switch_page("views/whatif.py").run()
    assert not at.exception
    for key in ("wi_cut", "wi_add"):
        assert at.multiselect(key=key).proto.select_all == 0  # no "Select all N matches" entry
