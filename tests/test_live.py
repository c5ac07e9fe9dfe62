"""Live training plots in Rerun (grd_viz.view.live): what the .rrd holds, a dead or vanishing viewer,
and a resumed run continuing the same recording and step axis."""

import json
import socket
import subprocess
import time

import pytest

from grd_viz.cli import main
from grd_viz.learn.trainer import train
from grd_viz.view.live import LiveLogger
from grd_viz.view.rerun_io import _rerun_binary, _wait_listening
from grd_viz.view.sinks import Sink

from .conftest import SYN, tiny_config
from .rrd_util import read_rrd, recording_ids, scalar_series

TRAIN = ["train", "--env", SYN, "--warmup-steps", "100", "--eval-every", "200", "--eval-episodes", "2",
         "--log-every", "100", "--hidden", "32", "--batch-size", "64", "--threads", "1", "--no-progress",
         "--no-compile"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _evals(run):
    return [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines() if '"eval"' in l]


def test_rerun_save_holds_losses_evals_figure_a1_and_edge_probabilities(tmp_path, capsys):
    run, rrd = tmp_path / "run", tmp_path / "run.rrd"
    assert main([*TRAIN, "--steps", "600", "--out", str(run), "--rerun-save", str(rrd)]) == 0
    ents = read_rrd(rrd)
    evals = _evals(run)
    assert [e["step"] for e in evals] == [200, 400, 600]
    # losses: one row per logging interval with updates (the first at step 100, the end of warm-up)
    for k in ("loss/rew", "loss/dyn", "loss/sp", "loss/sp_s2r", "loss/critic", "loss/actor", "loss/alpha"):
        pts = scalar_series(ents[f"/train/{k}"])
        assert [s for s, _ in pts] == [100, 200, 300, 400, 500, 600], k
    assert len(scalar_series(ents["/train/sps"])) == 6 and len(scalar_series(ents["/train/kept/s2r"])) == 6
    # eval series: as many rows as evaluations, equal to metrics.jsonl
    for key, field in (("return", "eval_return"), ("reward_corr", "reward_corr"), ("reward_mse", "reward_mse")):
        pts = scalar_series(ents[f"/eval/{key}"])
        assert [s for s, _ in pts] == [200, 400, 600]
        # an undefined value (corr of a constant r~, as when every reward edge is off) is null in
        # the jsonl and NaN in Rerun
        expect = [float("nan") if e[field] is None else e[field] for e in evals]
        assert [v for _, v in pts] == pytest.approx(expect, nan_ok=True)
    # Figure A1 of each evaluation, on its own entity, equal to the jsonl curves
    for e in evals:
        for name in ("grounded", "redistributed"):
            pts = scalar_series(ents[f"/eval/figure_a1/step_{e['step']:08d}/{name}"], "episode_step")
            assert [t for t, _ in pts] == list(range(50))
            assert [v for _, v in pts] == pytest.approx(e["curve"][name], rel=1e-5, abs=1e-6)
    # edge probabilities of s->r and a->r, labelled
    for name, n in (("s2r", 6), ("a2r", 3)):
        for i in range(n):
            rows = ents[f"/eval/p_edge/{name}/{i}"]
            pts = scalar_series(rows)
            assert [v for _, v in pts] == pytest.approx([e["p_edge"][name][i] for e in evals], abs=1e-5)
            assert any(r["_static"] and r.get("SeriesLines:names") for r in rows)
    # the graph, updated at each evaluation, and a default blueprint
    graph_rows = [r for r in ents["/graph"] if not r["_static"]]
    assert len(graph_rows) == 3 and all(r["GraphNodes:node_ids"] for r in graph_rows)
    assert len(scalar_series(ents["/episode/return"])) == 12
    assert "live logging: saving to" in capsys.readouterr().err
    from rerun.chunk import RrdReader

    assert len(RrdReader(str(rrd)).blueprints()) == 1  # the default layout travels with the recording


def test_eval_frames_every_e_evaluations(tmp_path):
    import io

    from PIL import Image

    rrd = tmp_path / "f.rrd"
    assert main([*TRAIN, "--env", "HalfCheetah-v5", "--max-episode-steps", "100", "--steps", "400",
                 "--warmup-steps", "200", "--out", str(tmp_path / "run"), "--rerun-save", str(rrd),
                 "--rerun-frames-every", "2"]) == 0
    frames = [r for r in read_rrd(rrd)["/eval/frames"] if not r["_static"]]
    assert len(frames) == 10  # evaluations at 200 and 400: the 2nd renders its 100-step episode, every 10th frame
    img = Image.open(io.BytesIO(bytes(frames[0]["EncodedImage:blob"][0])))
    assert img.size == (320, 240)


def test_a_run_pointed_where_nothing_listens_finishes_and_checkpoints(tmp_path, capsys):
    run = tmp_path / "run"
    port = _free_port()
    assert main([*TRAIN, "--steps", "300", "--out", str(run), "--rerun-connect",
                 f"rerun+http://127.0.0.1:{port}/proxy"]) == 0
    assert (run / "checkpoint.pt").exists() and [e["step"] for e in _evals(run)] == [200, 300]  # and at the end
    err = capsys.readouterr().err
    assert err.count("live logging is off") == 1 and "nothing answers" in err


def test_a_viewer_that_goes_away_mid_run_never_stops_training(tmp_path):
    port, web = _free_port(), _free_port()
    server = subprocess.Popen([_rerun_binary(), "--serve-web", "--bind", "127.0.0.1", "--port", str(port),
                               "--web-viewer-port", str(web)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert _wait_listening("127.0.0.1", port, 20)
        said = []
        logger = LiveLogger(Sink("connect", url=f"rerun+http://127.0.0.1:{port}/proxy"), echo=said.append)

        def on_event(kind, record):
            logger(kind, record)
            if kind == "eval" and record["step"] == 200:
                server.kill()
                server.wait()
            if kind == "eval" and record["step"] == 400:  # give the worker time to notice the lost viewer
                deadline = time.monotonic() + 20
                while logger.alive and time.monotonic() < deadline:
                    time.sleep(0.05)

        path = train(tiny_config(tmp_path, steps=800), on_event=on_event)
        assert path.exists()
        assert said[0].startswith("live logging: streaming to")
        stopped = [m for m in said if "stopped" in m or "may not have reached" in m]
        assert len(stopped) == 1, said
        assert not logger.alive
    finally:
        server.kill()


def test_a_resumed_run_continues_the_same_recording_and_step_axis(tmp_path):
    run = tmp_path / "run"
    a, b = tmp_path / "a.rrd", tmp_path / "b.rrd"
    assert main([*TRAIN, "--steps", "400", "--out", str(run), "--rerun-save", str(a)]) == 0
    assert main(["train", "--resume", str(run / "checkpoint.pt"), "--steps", "600", "--no-progress",
                 "--rerun-save", str(b)]) == 0
    assert recording_ids(a) == recording_ids(b)
    first = [s for s, _ in scalar_series(read_rrd(a)["/eval/return"])]
    second = [s for s, _ in scalar_series(read_rrd(b)["/eval/return"])]
    assert first == [200, 400] and second == [600]
    losses = [s for s, _ in scalar_series(read_rrd(b)["/train/loss/rew"])]
    assert losses and min(losses) > 400


def test_tensorboard_event_files_hold_the_runs_scalars(tmp_path):
    """--tensorboard DIR: event files under DIR/<run name>, read back with the tensorboard package's reader."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "run"
    assert main([*TRAIN, "--steps", "400", "--out", str(run), "--tensorboard", str(tmp_path / "tb")]) == 0
    acc = EventAccumulator(str(tmp_path / "tb" / "run"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"train/loss/rew", "train/loss/dyn", "train/sps", "episode/return", "eval/eval_return",
            "eval/reward_corr"} <= tags
    evals = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines() if '"eval"' in l]
    got = acc.Scalars("eval/eval_return")
    assert [e.step for e in got] == [e["step"] for e in evals] == [200, 400]
    assert [round(e.value, 4) for e in got] == [round(e["eval_return"], 4) for e in evals]
    assert abs(got[0].wall_time - evals[0]["time"]) < 1e-3
