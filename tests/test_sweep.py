"""grd-viz sweep: the grid and its refusals (no Ray needed), and a real sweep on a local Ray with a
trial killed mid-run and resumed by running the sweep again."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from grd_viz.cli import main
from grd_viz.config import as_flags
from grd_viz.errors import GrdVizError
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.store import runfolder
from grd_viz.sweep.engine import check_address
from grd_viz.sweep.spec import (
    SweepSpec,
    load_file,
    parse_assignment,
    parse_axis,
    read_manifest,
)

SYN = "grd_viz/CausalChain-v0"
TINY = {"steps": 600, "warmup_steps": 100, "eval_every": 300, "checkpoint_every": 150, "log_every": 100,
        "hidden": 32, "batch_size": 64, "eval_episodes": 1, "compile": False}


def test_the_grid_names_every_trial_and_rebuilds_its_config_as_flags(tmp_path):
    spec = SweepSpec(envs=[SYN], methods=["grd", "rrd"], seeds=[0, 1], out=tmp_path, config=dict(TINY),
                     grid={"causal_lr": [1e-3, 5e-3]}, per_method={"rrd": {"rrd_samples": 32}})
    trials = spec.trials()
    assert len(trials) == 8
    names = [t.name for t in trials]
    assert "grd_viz_CausalChain-v0-grd-causal_lr=0.001-s0" in names and len(set(names)) == 8
    rrd = next(t for t in trials if t.method == "rrd")
    assert rrd.config.rrd_samples == 32 and rrd.config.steps == TINY["steps"]
    assert rrd.group == "grd_viz_CausalChain-v0-rrd-causal_lr=0.001"
    from grd_viz.cli import build_parser

    for t in trials[:3]:  # the flags parse back to the same config
        args = build_parser().parse_args(["train", "--out", t.config.out, *as_flags(t.config)])
        from grd_viz.config import TrainConfig

        fields = {k: v for k, v in vars(args).items() if k in TrainConfig.__dataclass_fields__}
        assert TrainConfig(**fields).to_dict() == t.config.to_dict()


def test_a_sweep_file_and_its_refusals(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('out = "x"\nenvs = ["grd_viz/CausalChain-v0"]\nmethods = ["grd"]\nseeds = [3]\n'
                 '[config]\nsteps = 500\n[grid]\nhidden = [32, 64]\n[method.grd]\ncausal_lr = 0.005\n')
    d = load_file(f)
    assert d["config"] == {"steps": 500} and d["grid"] == {"hidden": [32, 64]} and d["per_method"] == {
        "grd": {"causal_lr": 0.005}}
    for text, msg in (('[config]\nstepz = 3\n', "TrainConfig has no field 'stepz'"),
                      ('[config]\nseed = 3\n', "a sweep sets seed itself"),
                      ('envs = "HalfCheetah-v5"\n', "envs must be a list"),
                      ('[grid]\nlr = 0.1\n', "must be a non-empty list"),
                      ('colour = 1\n', "unknown key 'colour'"),
                      ('envs = [\n', "not valid TOML")):
        f.write_text(text)
        with pytest.raises(GrdVizError, match=msg):
            load_file(f)
    assert parse_assignment("eval-every=5000") == ("eval_every", 5000)
    assert parse_axis("causal_lr=1e-3,5e-3") == ("causal_lr", [0.001, 0.005])
    with pytest.raises(GrdVizError, match="write KEY=V1,V2"):
        parse_axis("causal_lr")


@pytest.mark.parametrize("extra, message", [
    (["--envs", "NoSuchEnv-v9"], "trial NoSuchEnv-v9-grd-s0: environment 'NoSuchEnv-v9'"),
    (["--set", 'env_kwargs={"nosuch": 1}'], "refused its arguments"),  # before any trial, not in each
    (["--set", 'env_kwargs={"render_mode": "human"}'], "'render_mode' sets up rendering"),
    (["--methods", "grd", "magic"], "unknown method 'magic' in the sweep: choose from grd"),
    (["--set", "stepz=10"], "--set 'stepz=10': TrainConfig has no field 'stepz'"),
    (["--grid", "lr=0.1,fast"], "--lr must be of type float"),
    (["--address", "127.0.0.1:1"], "--address 127.0.0.1:1: nothing listens there"),
    (["--seeds", "0", "0"], "seeds must be distinct"),
])
def test_bad_input_is_one_line_before_any_trial_starts(tmp_path, capsys, extra, message):
    out = tmp_path / "sweep"
    argv = ["sweep", "--envs", SYN, "--methods", "grd", "--seeds", "0", "--out", str(out), "--set", "steps=300"]
    assert main([*argv, *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert not out.exists()  # nothing started, nothing written


def test_an_address_is_checked_for_a_listener():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        check_address(f"127.0.0.1:{s.getsockname()[1]}")  # something listens: accepted
    with pytest.raises(GrdVizError, match="write HOST:PORT"):
        check_address("nonsense")


def _sweep_cmd(out: Path) -> list[str]:
    sets = [x for k, v in TINY.items() for x in ("--set", f"{k}={str(v).lower()}")]
    return [sys.executable, "-m", "grd_viz.cli", "sweep", "--envs", SYN, "--methods", "grd", "rrd", "--seeds", "0",
            "--out", str(out), "--cpus-per-trial", "1", "--no-progress", *sets]


def _lock_pid(folder: Path) -> int | None:
    try:
        pid = int((folder / "run.lock").read_text().strip())
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except (OSError, ValueError):
        return None
    return pid if str(folder).encode() in cmdline else None


@pytest.mark.timeout(1500)  # two whole sweeps: on a loaded 2-core machine each can take minutes
def test_a_killed_trial_resumes_when_the_sweep_runs_again(tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "sweep"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    first = subprocess.Popen(_sweep_cmd(out), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True)
    victim = out / "grd_viz_CausalChain-v0-grd-s0"
    killed_at = None
    deadline = time.time() + 600
    while time.time() < deadline and first.poll() is None:  # kill it mid-run, after its first checkpoint
        pid = _lock_pid(victim)
        if pid and (victim / "checkpoint.pt").exists():
            try:
                step = load_checkpoint(victim / "checkpoint.pt").step
            except GrdVizError:
                step = 0
            if 0 < step < TINY["steps"]:
                os.kill(pid, signal.SIGKILL)
                killed_at = step
                break
        time.sleep(0.2)
    log, _ = first.communicate(timeout=600)
    assert killed_at is not None, log
    assert first.returncode == 1, log
    assert "1 trial(s) failed (grd_viz_CausalChain-v0-grd-s0" in log
    assert load_checkpoint(victim / "checkpoint.pt").step < TINY["steps"]

    again = subprocess.run(_sweep_cmd(out), capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stdout + again.stderr
    text = again.stdout + again.stderr
    assert "grd_viz_CausalChain-v0-grd-s0: resume from step" in text, text
    assert text.count("finished, skipped") == 1
    for name in ("grd-s0", "rrd-s0"):
        ck = load_checkpoint(out / f"grd_viz_CausalChain-v0-{name}" / "checkpoint.pt")
        assert ck.step == TINY["steps"]
    commands = [line for line in (victim / "train.log").read_text().splitlines() if line.startswith("== ")]
    assert len(commands) == 2 and "--resume" in commands[1] and "--resume" not in commands[0]
    step = int(text.split("grd_viz_CausalChain-v0-grd-s0: resume from step ")[1].split()[0])
    assert step >= killed_at > 0  # from its last checkpoint, not from 0
    manifest = read_manifest(out)
    assert manifest is not None and len(manifest["trials"]) == 2
    assert json.loads((out / "sweep.json").read_text())["methods"] == ["grd", "rrd"]


def test_ctrl_c_stops_the_sweep_and_every_trial_keeps_its_checkpoint(tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "grd_viz.cli", "sweep", "--envs", SYN, "--methods", "grd", "--seeds", "0", "1",
           "--out", str(out), "--no-progress", "--set", "steps=100000", "--set", "warmup_steps=200",
           "--set", "hidden=32", "--set", "batch_size=64", "--set", "compile=false", "--set", "eval_every=100000"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, "MUJOCO_GL": "egl"})
    folders = [out / f"grd_viz_CausalChain-v0-grd-s{s}" for s in (0, 1)]
    deadline = time.time() + 240
    while time.time() < deadline and not all(_lock_pid(f) for f in folders):
        time.sleep(0.5)
    pids = [_lock_pid(f) for f in folders]
    assert all(pids)
    # each trainer in its loop (its signal handler installed), not still building its model:
    # it has logged its first episode
    while time.time() < deadline and not all(runfolder.has_logged(f) for f in folders):
        time.sleep(0.5)
    assert all(runfolder.has_logged(f) for f in folders)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=180)
    assert p.returncode == 130 and "run the same command again to resume it" in err
    for f, pid in zip(folders, pids):
        assert not Path(f"/proc/{pid}").exists()  # no trainer left behind
        assert load_checkpoint(f / "checkpoint.pt").step > 0  # each wrote its checkpoint on the way out


def test_a_sweep_file_is_read_by_the_command_and_its_flags_override_it(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(f'out = "{tmp_path / "from-file"}"\nenvs = ["NoSuchEnv-v9"]\nmethods = ["grd"]\nseeds = [0]\n'
                 '[config]\nsteps = 300\n')
    assert main(["sweep", str(f)]) == 2  # the file's env is checked before anything starts
    assert "trial NoSuchEnv-v9-grd-s0: environment 'NoSuchEnv-v9'" in capsys.readouterr().err
    assert main(["sweep", str(f), "--envs", SYN, "--methods", "magic"]) == 2  # the flags win over the file
    assert "unknown method 'magic'" in capsys.readouterr().err
    assert not (tmp_path / "from-file").exists()
