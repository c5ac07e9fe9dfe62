import json
import shutil
import signal
import subprocess
import sys
import time

import pytest

from .conftest import SYN
from .forked_cli import run_many

CLI = [sys.executable, "-m", "grd_viz.cli"]


def run(*args, timeout=300):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def test_train_halfcheetah_then_info(tmp_path):
    out = tmp_path / "hc"
    r = run("train", "--env", "HalfCheetah-v5", "--steps", "300", "--warmup-steps", "150", "--max-episode-steps", "100",
            "--eval-every", "300", "--eval-episodes", "1", "--log-every", "100", "--hidden", "64",
            "--no-compile", "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert (out / "checkpoint.pt").exists() and (out / "metrics.jsonl").exists()
    info, as_json = run_many([["info", out / "checkpoint.pt"], ["info", out / "checkpoint.pt", "--json"]],
                             tmp_path / "io")
    assert info.returncode == 0, info.stderr
    assert "HalfCheetah-v5" in info.stdout and "step 300" in info.stdout and "reward parents (state" in info.stdout
    j = json.loads(as_json.stdout)
    assert j["env"] == "HalfCheetah-v5" and j["obs_dim"] == 17 and j["step"] == 300
    assert all(0 <= p["p_edge"] <= 1 for p in j["reward_parents"]["state"] + j["reward_parents"]["action"])
    assert {p["label"] for p in j["reward_parents"]["state"]} <= {
        "rootz position", "rooty angle", "bthigh angle", "bshin angle", "bfoot angle", "fthigh angle", "fshin angle",
        "ffoot angle", "rootx velocity", "rootz velocity", "rooty angular velocity", "bthigh angular velocity",
        "bshin angular velocity", "bfoot angular velocity", "fthigh angular velocity", "fshin angular velocity",
        "ffoot angular velocity"}


USER_ERRORS = [
    (["train", "--env", "NoSuchEnv-v0", "--steps", "10"], "not available"),
    (["train", "--steps", "0"], "--steps must be >= 1"),
    (["train", "--steps", "ten"], "invalid int value"),
    (["train", "--env-kwargs", "{bad"], "not valid JSON"),
    (["train", "--method", "magic"], "unknown"),
    (["train", "--env", SYN, "--env-kwargs", '{"no_such_arg": 1}', "--steps", "10"], "refused its arguments"),
    (["train", "--resume", "/nonexistent/ckpt.pt"], "no such file"),
    (["info", "/nonexistent/ckpt.pt"], "no such file"),
    (["frobnicate"], "invalid choice"),
    (["train", "--step", "100"], "unrecognized arguments: --step 100; did you mean --steps?"),  # no abbreviations
    (["replay", "--no-rend"], "did you mean --no-render?"),
]


@pytest.fixture(scope="module")
def user_errors(tmp_path_factory):
    """Each of USER_ERRORS run once (one forked process each)."""
    return run_many([args for args, _ in USER_ERRORS], tmp_path_factory.mktemp("user-errors"))


@pytest.mark.parametrize("case", range(len(USER_ERRORS)), ids=[" ".join(a) for a, _ in USER_ERRORS])
def test_user_errors_are_one_line_and_exit_2(user_errors, case):
    r = user_errors[case]
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("grd-viz: error:") and USER_ERRORS[case][1] in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_info_on_a_non_checkpoint(tmp_path):
    p = tmp_path / "notes.pt"
    p.write_text("hello")
    r = run("info", str(p))
    assert r.returncode == 2 and str(p) in r.stderr and "Traceback" not in r.stderr


def test_ctrl_c_writes_checkpoint_and_exits_cleanly(tmp_path):
    out = tmp_path / "int"
    proc = subprocess.Popen([*CLI, "train", "--env", SYN, "--steps", "100000", "--warmup-steps", "100",
                             "--hidden", "32", "--eval-every", "100000", "--checkpoint-every", "100000",
                             "--log-every", "200", "--no-compile", "--out", str(out), "--no-progress",
                             "--threads", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    metrics = out / "metrics.jsonl"
    deadline = time.time() + 500  # generous: a busy machine is slow, the test is about behaviour
    while time.time() < deadline and not (metrics.exists() and "loss/rew" in metrics.read_text()):
        time.sleep(0.5)
    assert "loss/rew" in metrics.read_text(), "training never reached its first logging interval"
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:  # say where it was, then fail
        spy = shutil.which("py-spy")
        where = subprocess.run([spy, "dump", "--pid", str(proc.pid)], capture_output=True,
                               text=True).stdout if spy else ""
        proc.kill()
        _, err = proc.communicate()
        pytest.fail(f"still running 120 s after SIGINT\nstderr: {err[-3000:]}\n{where}")
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "checkpoint written" in err
    info = run("info", str(out / "checkpoint.pt"), "--json")
    assert info.returncode == 0 and json.loads(info.stdout)["step"] >= 200  # the step it stopped at, past its first log


def test_info_says_what_a_checkpoint_does_not_hold(tmp_path):
    """A method without masks has no reward parents (null, not empty lists); a run stopped in
    its warm-up says it never updated; the evaluations shown say how many there are."""
    from grd_viz.learn.trainer import train

    from .conftest import tiny_config

    rrd = train(tiny_config(tmp_path / "rrd", method="rrd", steps=200, eval_every=100, checkpoint_every=200))
    warm = train(tiny_config(tmp_path / "warm", steps=90, warmup_steps=100, eval_every=45, checkpoint_every=90))
    of_rrd, of_warm, shipped = run_many([["info", rrd, "--json"], ["info", warm], ["info"]], tmp_path / "io")
    j = json.loads(of_rrd.stdout)
    assert j["reward_parents"] is None and j["compact_policy_state"] is None
    out = of_warm.stdout
    assert "never updated" in out and "evaluations (all 2)" in out
    out = shipped.stdout  # the shipped model: 20 evaluations, and its P(edge) of each reward parent
    from grd_viz.learn.runstate import load_checkpoint
    from grd_viz.store.shipped import default_checkpoint

    p = load_checkpoint(default_checkpoint()).masks["probs"]["s2r"][8].item()
    assert "evaluations (last 10 of 20)" in out and f"rootx velocity ({p:.2f})" in out


def test_the_progress_bar_shows_this_steps_eval_one_speed_and_the_end_says_what_was_learned(tmp_path):
    out = tmp_path / "pb"
    r = run("train", "--env", SYN, "--steps", "600", "--warmup-steps", "200", "--eval-every", "300",
            "--eval-episodes", "1", "--log-every", "100", "--hidden", "32", "--no-compile", "--threads", "1",
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    last = r.stderr.replace("\r", "\n").strip().splitlines()[-1]
    final = next(l for l in r.stdout.splitlines() if l.startswith("final eval return"))
    assert f"eval={float(final.split()[3]):.1f}" in last, (last, final)  # the eval of step 600, not of 300
    assert "sps=" not in last and last.count("step/s") == 1 and len(last) <= 120
    assert any(l.startswith("reward parents:") for l in r.stdout.splitlines())


def test_a_run_shorter_than_its_eval_interval_still_evaluates_at_its_end(tmp_path):
    """--steps below --eval-every: one evaluation, at the last step, and the run says so first."""
    out = tmp_path / "short"
    r = run("train", "--env", SYN, "--steps", "300", "--warmup-steps", "100", "--eval-every", "10000",
            "--eval-episodes", "1", "--hidden", "32", "--no-compile", "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "evaluates once, at its last step" in r.stderr
    assert "final eval return - (" not in r.stdout and "final eval return " in r.stdout
    evals = [json.loads(l) for l in (out / "metrics.jsonl").read_text().splitlines() if '"eval"' in l]
    assert [e["step"] for e in evals] == [300]


def test_a_static_figure_shows_every_step(tmp_path, tiny_checkpoint, monkeypatch):
    """A .png of a 1000-step episode's Figure A1 has no range slider and its x axis spans every step;
    the .html opens on the first steps with the slider."""
    import numpy as np

    from grd_viz import cli
    from grd_viz.view import rollout
    from grd_viz.view.figures import rewards, static

    g = np.sin(np.arange(1000) / 30.0)
    long = rollout.EpisodeData(0, np.zeros((1000, 6)), np.zeros((1000, 3)), np.zeros((1000, 6)), g, g + 0.1,
                               rollout.summarize(0, 0, g, g + 0.1))
    monkeypatch.setattr(rollout, "episode", lambda *a, **k: long)
    drawn = []
    monkeypatch.setattr(static, "write_static", lambda fig, path, **kw: drawn.append(fig))
    assert cli.main(["figure", str(tiny_checkpoint), "-o", str(tmp_path / "f.png")]) == 0
    fig = drawn[0]
    assert not fig.layout.xaxis.rangeslider.visible and fig.layout.xaxis.range is None
    assert "slider" not in fig.layout.title.text
    interactive = rewards.figure_a1(long)
    assert interactive.layout.xaxis.rangeslider.visible and "slider below" in interactive.layout.title.text
