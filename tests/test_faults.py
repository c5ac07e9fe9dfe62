"""Faults a run and the commands meet beyond bad input: a full disk, a folder that may not be
written, a killed parent, a Ray that already runs, a port in use, wrong types in a sweep file,
env kwargs that would crash a run. Each test is the probe that found the fault."""

import errno
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from grd_viz.errors import GrdVizError
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.learn.trainer import train
from grd_viz.store import runfolder

from .conftest import SYN, tiny_config
from .forked_cli import run_many

CLI = [sys.executable, "-m", "grd_viz.cli"]


def _files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


def _whole_lines(path: Path) -> list[dict]:
    raw = path.read_bytes()
    assert raw == b"" or raw.endswith(b"\n"), "a line is cut"
    return [json.loads(l) for l in raw.splitlines()]


# ------------------------------------------------------------------ 1. a full disk
def test_a_disk_too_small_for_a_checkpoint_is_found_before_a_byte_is_written(tmp_path, monkeypatch):
    monkeypatch.setattr(runfolder, "free_bytes", lambda folder: 200_000)
    cfg = tiny_config(tmp_path)
    with pytest.raises(GrdVizError) as e:
        train(cfg)
    msg = str(e.value)
    assert "\n" not in msg and str(cfg.out) in msg and "no room for the checkpoint of step 200" in msg
    assert "needs about" in msg and "0.19 MB are free" in msg
    assert _files(Path(cfg.out)) <= {"metrics.jsonl", "run.lock"}  # no buffer without its checkpoint
    _whole_lines(Path(cfg.out) / "metrics.jsonl")


@pytest.mark.parametrize("where", ["buffer", "checkpoint"])
def test_a_disk_that_fills_midway_leaves_the_last_checkpoint_and_no_part_of_the_new_one(tmp_path, monkeypatch, where):
    """The second checkpoint's write fails with ENOSPC (as np.savez reports it) or torch's
    'unexpected pos' RuntimeError: the first checkpoint stays whole with its own buffer, no
    temporary or orphan file is left, the error is one line, and the run resumes from step 200."""
    cfg = tiny_config(tmp_path)
    calls = {"n": 0}
    if where == "buffer":
        real = np.savez

        def savez(f, **arrays):
            calls["n"] += 1
            if calls["n"] == 2:
                f.write(b"x" * 1000)
                raise OSError(errno.ENOSPC, "No space left on device")
            return real(f, **arrays)
        monkeypatch.setattr(np, "savez", savez)
    else:
        real = torch.save

        def save(obj, f, *a, **k):
            calls["n"] += 1
            if calls["n"] == 2:
                f.write(b"PK" + b"x" * 1000)
                raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 1000 vs 900")
            return real(obj, f, *a, **k)
        monkeypatch.setattr(torch, "save", save)
    with pytest.raises(GrdVizError) as e:
        train(cfg)
    msg = str(e.value)
    assert "\n" not in msg and "writing the checkpoint of step 400 failed" in msg
    assert "its last checkpoint (step 200) is whole" in msg and "--resume" in msg
    out = Path(cfg.out)
    assert _files(out) == {"checkpoint.pt", "buffer-200.npz", "metrics.jsonl", "run.lock"}
    assert load_checkpoint(out / "checkpoint.pt").step == 200
    _whole_lines(out / "metrics.jsonl")
    monkeypatch.undo()
    done = load_checkpoint(train(tiny_config(tmp_path), resume=out / "checkpoint.pt"))
    assert done.step == 400 and _files(out) == {"checkpoint.pt", "buffer-400.npz", "metrics.jsonl", "run.lock"}


def test_a_metrics_line_the_disk_cuts_short_is_taken_back(tmp_path, monkeypatch):
    real = os.write
    seen = {"n": 0}

    def write(fd, data):
        if data.startswith(b'{"kind": "train"'):
            seen["n"] += 1
            if seen["n"] == 3:  # half the line reaches the disk, then it is full
                real(fd, data[: len(data) // 2])
                raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd, data)

    monkeypatch.setattr(os, "write", write)
    cfg = tiny_config(tmp_path)
    with pytest.raises(GrdVizError) as e:
        train(cfg)
    monkeypatch.undo()
    assert "writing metrics.jsonl failed: the disk is full" in str(e.value)
    lines = _whole_lines(Path(cfg.out) / "metrics.jsonl")
    assert [l["step"] for l in lines if l["kind"] == "train"] == [100, 200]


# ------------------------------------------------------------------ 2. a folder the user may not write
NOT_WRITABLE = [["graph", "{ck}", "-o", "{ro}/g.html"], ["figure", "{ck}", "-o", "{ro}/f.json"],
                ["replay", "{ck}", "--no-render", "--save", "{ro}/r.rrd"]]


@pytest.fixture(scope="module")
def not_writable(tmp_path_factory, tiny_checkpoint):
    """Each of NOT_WRITABLE aimed at a folder this user cannot create files in: a mode-555 folder,
    or for root (whom modes do not stop) sysfs, where no process may create a file. Returns the
    folder, what it held before, and the runs."""
    root = tmp_path_factory.mktemp("not-writable")
    if os.geteuid() == 0:
        ro = Path("/sys")
    else:
        ro = root / "ro"
        ro.mkdir()
        os.chmod(ro, 0o555)
    before = set(ro.iterdir())
    runs = run_many([[a.format(ck=tiny_checkpoint, ro=ro) for a in cmd] for cmd in NOT_WRITABLE], root / "io")
    return ro, before, runs


@pytest.mark.parametrize("cmd", range(len(NOT_WRITABLE)), ids=[c[0] for c in NOT_WRITABLE])
def test_an_output_in_a_folder_the_user_may_not_write_is_one_line(not_writable, cmd):
    readonly, before, runs = not_writable
    r = runs[cmd]
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot be written" in lines[0] and str(readonly) in lines[0], r.stderr
    assert "Traceback" not in r.stderr and set(readonly.iterdir()) == before


# ------------------------------------------------------------------ 5. a Ray that already runs
def test_a_local_sweep_starts_its_own_ray_whatever_else_runs(tmp_path, capsys, monkeypatch):
    """RAY_ADDRESS (what a `ray start --head` in the same shell leaves, or an admin's default) is
    not joined by a sweep without --address: it starts its own Ray; --address joins on purpose."""
    from grd_viz.cli import main

    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")  # a cluster that is not there: joining it would fail
    out = tmp_path / "sw"
    rc = main(["sweep", "--envs", SYN, "--methods", "grd", "--seeds", "0", "--out", str(out), "--no-progress",
               "--set", "steps=150", "--set", "warmup_steps=50", "--set", "hidden=32", "--set", "compile=false",
               "--set", "eval_every=150", "--set", "eval_episodes=1"])
    assert rc == 0, capsys.readouterr().err
    assert load_checkpoint(next(out.glob("*/checkpoint.pt"))).step == 150


# ------------------------------------------------------------------ 6. wrong types in a sweep file
@pytest.mark.parametrize("text, words", [
    ("config = [1, 2]", "config must be a table"),
    ("method = 5", "method must be a table"),
    ('cpus_per_trial = "two"', "cpus_per_trial must be a number"),
    ("envs = [1]", "envs must be a list of env ids"),
    ("seeds = [0, true]", "seeds must be a list of integers"),
    ("out = 5", "out must be a folder's path as a string"),
    ("[method.grd]\nsteps = 5\n[method]\nrrd = 3", ""),  # not TOML (a table defined twice)
    ("methods = [\"grd\"]\n[method]\ngrd = 3", "[method.grd] must be a table"),
])
def test_wrong_types_in_a_sweep_file_are_one_line_and_nothing_is_written(tmp_path, capsys, text, words):
    from grd_viz.cli import main

    f = tmp_path / "s.toml"
    f.write_text(text + "\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("grd-viz: error:") and words in err, err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ 7. env kwargs that would crash a run
CRASHING_KWARGS = [
    ("HalfCheetah-v5", '{"ctrl_cost_weight": "abc"}', "fails its first step (TypeError"),
    ("HalfCheetah-v5", '{"render_mode": "human"}', "'render_mode' sets up rendering"),
    (SYN, '{"noise": NaN}', "'noise' is nan, not a finite number"),
    ("nosuchmod:Foo-v0", "{}", "module 'nosuchmod' is not installed"),
]


@pytest.fixture(scope="module")
def crashing_kwargs(tmp_path_factory):
    root = tmp_path_factory.mktemp("kwargs")
    outs = [root / f"run{i}" for i in range(len(CRASHING_KWARGS))]
    cmds = [["train", "--env", env, "--env-kwargs", kwargs, "--steps", "100", "--out", out]
            for (env, kwargs, _), out in zip(CRASHING_KWARGS, outs)]
    return list(zip(run_many(cmds, root / "io"), outs))


@pytest.mark.parametrize("case", range(len(CRASHING_KWARGS)), ids=[f"{e} {k}" for e, k, _ in CRASHING_KWARGS])
def test_env_kwargs_that_would_crash_a_run_are_one_line_and_nothing_is_written(crashing_kwargs, case):
    r, out = crashing_kwargs[case]
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and CRASHING_KWARGS[case][2] in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert not out.exists()


# ------------------------------------------------------------------ 9. the dashboard on a port in use
def test_the_dashboard_on_a_port_in_use_says_so_before_it_claims_to_serve(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = subprocess.run([*CLI, "dashboard", "--port", str(port)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert lines == [f"grd-viz: error: --port {port} on 127.0.0.1 is in use: pick another with --port"], r.stderr
    assert "dashboard on" not in r.stdout + r.stderr


# ------------------------------------------------------------------ 10. a sweep whose driver is killed
@pytest.mark.timeout(1200)  # a sweep that starts Ray and trains: minutes on a loaded 2-core machine
def test_a_sweep_killed_with_its_driver_keeps_its_trials_progress(tmp_path):
    """kill -9 of the sweep's driver: Ray's workers go, and each trainer, told by PR_SET_PDEATHSIG,
    writes the checkpoint of the step it is at; the sweep run again resumes from there. The
    trial's checkpoint interval (a tenth of its steps) bounds what a harder kill loses."""
    out = tmp_path / "sw"
    cmd = [*CLI, "sweep", "--envs", SYN, "--methods", "grd", "--seeds", "0", "--out", str(out), "--no-progress",
           "--set", "steps=100000", "--set", "warmup_steps=100", "--set", "hidden=32", "--set", "compile=false",
           "--set", "eval_every=100000", "--set", "log_every=100"]
    driver = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run = out / "grd_viz_CausalChain-v0-grd-s0"
    try:
        deadline = time.time() + 600
        while time.time() < deadline:  # until it trains past its warm-up
            recs = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines()] \
                if (run / "metrics.jsonl").exists() else []
            if any(r["kind"] == "train" and r["step"] >= 600 for r in recs):
                break
            time.sleep(0.5)
        else:
            pytest.fail("the trial never trained")
        driver.kill()
        driver.wait(30)
        deadline = time.time() + 300
        while time.time() < deadline and runfolder.RunLock(run).path.exists():
            try:
                with runfolder.RunLock(run):
                    break  # the trainer let go of its folder
            except GrdVizError:
                time.sleep(0.5)
        ck = load_checkpoint(run / "checkpoint.pt")
        logged = max(json.loads(l)["step"] for l in (run / "metrics.jsonl").read_text().splitlines())
        assert ck.step >= 600 and ck.step >= logged - 100, (ck.step, logged)  # the step it was at, not step 0
        assert ck.config.checkpoint_every == 10000  # min(10000, steps // 10)
    finally:
        driver.kill()
        subprocess.run(["pkill", "-f", str(out)], check=False)
