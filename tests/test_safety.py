"""Nothing from a file runs, no run is lost, one bad file never takes a view down.

Probes as an attacker or a clumsy user would make them: an env id that names a module, runs into
a folder that holds a run, two runs on one folder, kill -9 inside every write, well-formed but
wrong checkpoints, bad metrics lines, and a signal to a serving replay.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import torch

from grd_viz.errors import CheckpointError, GrdVizError
from grd_viz.learn.buffer import ReplayBuffer
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.learn.trainer import train
from grd_viz.store import runfolder
from grd_viz.store.checkpoint import save_atomic

from .conftest import SYN, tiny_config
from .forked_cli import run_many

CLI = [sys.executable, "-m", "grd_viz.cli"]
APP = str(Path(__file__).resolve().parent.parent / "app" / "dashboard.py")


def cli(*args, cwd=None, env=None, timeout=300):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout, cwd=cwd,
                          env={**os.environ, **(env or {})})


def one_line_error(r, *words):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and lines[0].startswith("grd-viz: error:") and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


# ------------------------------------------------------------------ 1. an env id never imports from a file
@pytest.fixture(scope="module")
def evil(tmp_path_factory, tiny_checkpoint):
    """A folder holding ``evilmod.py`` (it writes a marker file when imported) and a checkpoint
    whose env id is ``evilmod:Foo-v0``."""
    root = tmp_path_factory.mktemp("evil")
    marker = root / "MARKER"
    (root / "evilmod.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    data = torch.load(tiny_checkpoint, weights_only=True)
    data["env"]["id"] = data["config"]["env"] = "evilmod:Foo-v0"
    save_atomic(data, root / "run" / "checkpoint.pt")
    return root, marker


@pytest.mark.parametrize("cmd", [
    ["replay", "{ckpt}", "--save", "{root}/x.rrd", "--no-render"],
    ["figure", "{ckpt}", "-o", "{root}/f.json"],
    ["train", "--resume", "{ckpt}", "--steps", "1000"],
    ["info", "{ckpt}"],
    ["graph", "{ckpt}", "-o", "{root}/g.json"],
])
def test_an_env_id_from_a_checkpoint_imports_nothing(evil, cmd):
    root, marker = evil
    args = [a.format(ckpt=root / "run" / "checkpoint.pt", root=root) for a in cmd]
    r = cli(*args, cwd=root, env={"PYTHONPATH": str(root)})  # the module is right there on the import path
    assert not marker.exists(), f"{cmd[0]} imported the checkpoint's module"
    if cmd[0] in ("info", "graph"):  # they need no env
        assert r.returncode == 0, r.stderr
    else:
        one_line_error(r, "evilmod", "--env-module evilmod")


def test_a_module_named_by_the_user_is_imported(evil):
    """The positive control: the probe above would see an import, and --env-module is the way in."""
    root, marker = evil
    r = cli("figure", str(root / "run" / "checkpoint.pt"), "-o", str(root / "f.json"), "--env-module", "evilmod",
            cwd=root, env={"PYTHONPATH": str(root)})
    assert marker.exists() and r.returncode == 2 and "Foo-v0" in r.stderr  # imported; it registers no env
    marker.unlink()


def test_no_dashboard_page_imports_a_checkpoints_module(evil, monkeypatch):
    from streamlit.testing.v1 import AppTest

    root, marker = evil
    monkeypatch.chdir(root)
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setenv("GRD_VIZ_FOLDER", str(root))
    at = AppTest.from_file(APP, default_timeout=120)
    at.run()
    assert not at.exception
    for page in ("runs", "graph", "masks", "rewards", "compare", "training"):
        at.switch_page(f"views/{page}.py").run()
        assert not at.exception, page
        assert not marker.exists(), page
    at.switch_page("views/rewards.py").run()
    assert any("--env-module evilmod" in w.value for w in at.warning), [w.value for w in at.warning]


def test_the_dashboard_server_does_not_put_the_working_folder_on_the_import_path(monkeypatch, tmp_path):
    """``grd-viz dashboard`` starts Streamlit with ``python -P``: a ``.py`` in the working folder
    shadows no module of the app's."""
    import grd_viz.cli as c

    seen = {}
    monkeypatch.setattr(os, "execve", lambda exe, cmd, env: seen.update(cmd=cmd, env=env) or sys.exit(0))
    with pytest.raises(SystemExit):
        c.main(["dashboard", str(tmp_path), "--env-module", "my_envs"])
    assert seen["cmd"][1:4] == ["-P", "-m", "streamlit"]
    assert seen["env"]["GRD_VIZ_ENV_MODULES"] == "my_envs" and seen["env"]["GRD_VIZ_ANY_FOLDER"] == ""


# ------------------------------------------------------------------ 2, 3. no silent overwrite; one writer
def test_training_into_a_folder_that_holds_a_run_is_refused(tmp_path):
    cfg = tiny_config(tmp_path, steps=200, eval_every=200, checkpoint_every=200)
    train(cfg)
    run = Path(cfg.out)
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    with pytest.raises(GrdVizError, match="holds a run already: continue it with --resume .* --overwrite"):
        train(tiny_config(tmp_path, steps=100, seed=3))
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before  # nothing touched
    train(tiny_config(tmp_path, steps=100, eval_every=100, checkpoint_every=100, seed=3), overwrite=True)
    assert load_checkpoint(run / "checkpoint.pt").step == 100


def test_a_run_stopped_while_setting_up_leaves_nothing_that_refuses_the_same_command(tmp_path):
    cfg = tiny_config(tmp_path, steps=100, eval_every=100, checkpoint_every=100)
    run = Path(cfg.out)
    run.mkdir(parents=True)
    (run / "metrics.jsonl").write_text("")  # what a Ctrl-C before the first step leaves
    train(cfg)
    assert load_checkpoint(run / "checkpoint.pt").step == 100
    other = Path(tmp_path / "logged")
    other.mkdir()
    (other / "metrics.jsonl").write_text('{"kind": "episode", "step": 50, "return": 1.0, "length": 50}\n')
    with pytest.raises(GrdVizError, match="holds a run already"):  # one logged line is a run's
        train(tiny_config(tmp_path, steps=100, out=str(other)))


def test_the_default_run_folder_is_not_the_shipped_models():
    from grd_viz.config import TrainConfig
    from grd_viz.store.shipped import MODELS_DIR

    for env in (SYN, "HalfCheetah-v5"):
        d = Path(TrainConfig(env=env).run_dir())
        assert d.parts[0] == "runs" and not (Path.cwd() / d).resolve().is_relative_to(MODELS_DIR)


def test_the_readme_example_run_from_the_repository_leaves_the_shipped_model_alone(tmp_path):
    shipped = Path(__file__).resolve().parent.parent / "models" / "CausalChain-grd-s0"
    before = {p.name: p.read_bytes() for p in shipped.iterdir()}
    work = tmp_path / "repo"
    work.mkdir()
    (work / "models").symlink_to(shipped.parent)  # the repository's layout, seen from its root
    r = cli("train", "--env", SYN, "--steps", "150", "--warmup-steps", "100", "--eval-every", "150", "--eval-episodes",
            "1", "--hidden", "32", "--no-progress", "--no-compile", "--threads", "1", cwd=work)
    assert r.returncode == 0, r.stderr
    assert (work / "runs" / "CausalChain-grd-s0" / "checkpoint.pt").exists()
    assert {p.name: p.read_bytes() for p in shipped.iterdir()} == before


def test_a_second_run_on_one_folder_is_refused_and_a_stale_lock_is_not(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    with runfolder.RunLock(run):
        with pytest.raises(GrdVizError, match=rf"in use by another grd-viz train \(pid {os.getpid()}\)"):
            train(tiny_config(tmp_path, steps=100))
    # a run killed with the lock held: the kernel drops the flock, its lock file stays
    code = (f"from grd_viz.store.runfolder import RunLock; import os, signal; RunLock({str(run)!r}).acquire(); "
            f"os.kill(os.getpid(), signal.SIGKILL)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == -signal.SIGKILL
    assert (run / "run.lock").exists()
    train(tiny_config(tmp_path, steps=100, eval_every=100, checkpoint_every=100))
    assert load_checkpoint(run / "checkpoint.pt").step == 100


def test_two_cli_runs_on_one_out_one_is_refused(tmp_path):
    out = tmp_path / "shared"
    args = [*CLI, "train", "--env", SYN, "--steps", "100000", "--warmup-steps", "100", "--hidden", "32", "--out",
            str(out), "--no-progress", "--no-compile", "--threads", "1"]
    first = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not (out / "metrics.jsonl").exists():
            time.sleep(0.2)
        second = subprocess.run([*args, "--overwrite"], capture_output=True, text=True, timeout=120)
        one_line_error(second, "in use by another grd-viz train", f"pid {first.pid}")
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=120)
    assert first.returncode == 130


# ------------------------------------------------------------------ 4. kill -9 inside every write
KILLER = textwrap.dedent("""
    # killer.py CONF boundaries|around: a counting run of CONF in CONF.out/count, then, for each
    # kill point k, a forked child that trains CONF into CONF.out/k<k> and kills itself with SIGKILL
    # at its k-th write point (torch is imported once for all of them), then a resume of the middle
    # one. Prints "count BOUNDARIES TOTAL", "k STATUS WHAT" per child, and "resumed 0 REFILLED".
    import io, json, os, signal, sys
    from contextlib import contextmanager
    import grd_viz.store.atomic, grd_viz.learn.buffer, grd_viz.store.checkpoint, grd_viz.store.runfolder
    import grd_viz.learn.trainer
    from grd_viz.config import TrainConfig

    state = {"target": 0, "count": 0, "boundaries": []}

    def point(boundary=False):  # boundary: where the folder's state changes in kind, not one more chunk
        state["count"] += 1
        if boundary:
            state["boundaries"].append(state["count"])
        if state["count"] == state["target"]:
            os.kill(os.getpid(), signal.SIGKILL)

    class Killing:  # a file whose every write may be the last thing the process does, half written
        def __init__(self, f): self.f, self.first = f, True
        def write(self, b):
            point(self.first); self.first = False
            n = self.f.write(b[: len(b) // 2]); point(); return n + self.f.write(b[len(b) // 2:])
        def __getattr__(self, k): return getattr(self.f, k)

    real = grd_viz.store.atomic.open_atomic
    @contextmanager
    def open_atomic(path):
        with real(path) as f:
            yield Killing(f)
            point(True)   # written, not yet renamed
        point(True)       # renamed
    grd_viz.learn.buffer.open_atomic = grd_viz.store.checkpoint.open_atomic = open_atomic
    prune = grd_viz.store.runfolder.prune_buffers
    def pruning(*a, **k):
        point(True); prune(*a, **k); point(True)
    grd_viz.store.runfolder.prune_buffers = pruning

    def kill_points(total, boundaries, around):  # the first, the last and each boundary; around: the
        # points either side of each boundary too, and points spread over the whole run
        points = {1, 2, 3, total - 1, total, *boundaries}
        if around:
            points |= {k + d for k in boundaries for d in (-1, 1) if 1 <= k + d <= total}
            points |= set(range(5, total, max(1, total // 8)))
        return sorted(points)

    conf, around = json.loads(sys.argv[1]), sys.argv[2] == "around"
    out = conf["out"]
    # the counting run, in this process: its first-time costs (lazy imports, first allocations) are paid once
    grd_viz.learn.trainer.train(TrainConfig(**{**conf, "out": os.path.join(out, "count")}))
    print("count", len(state["boundaries"]), state["count"], flush=True)
    targets = kill_points(state["count"], state["boundaries"], around)
    for k in targets:
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            os.close(r)
            state.update(target=k, count=0)
            try:
                grd_viz.learn.trainer.train(TrainConfig(**{**conf, "out": os.path.join(out, f"k{k}")}))
                os.write(w, b"not-killed")
            except BaseException as e:
                os.write(w, repr(e).encode())
            os._exit(1)
        os.close(w)
        _, status = os.waitpid(pid, 0)
        said = b""
        while chunk := os.read(r, 65536):
            said += chunk
        os.close(r)
        print(k, -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status), said.decode() or "-",
              flush=True)
    # a resume of the middle one to 400 steps, in this process (never killed)
    mid = os.path.join(out, f"k{targets[len(targets) // 2]}")
    err, sys.stderr = sys.stderr, io.StringIO()
    try:
        grd_viz.learn.trainer.train(TrainConfig(**{**conf, "out": mid, "steps": 400}),
                                    resume=os.path.join(mid, "checkpoint.pt"))
    finally:
        said, sys.stderr = sys.stderr.getvalue(), err
    print("resumed", 0, "refilling" in said, flush=True)
""")


def _check_kills(tmp_path, around: bool):
    script = tmp_path / "killer.py"
    script.write_text(KILLER)
    cfg = tiny_config(tmp_path, steps=300, warmup_steps=100, checkpoint_every=100, eval_every=300, log_every=100)
    r = subprocess.run([sys.executable, str(script), json.dumps({**cfg.to_dict(), "out": str(tmp_path)}),
                        "around" if around else "boundaries"], capture_output=True, text=True,
                       timeout=3000 if around else 500)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = [line.split(" ", 2) for line in r.stdout.splitlines()]
    assert rows[0][0] == "count", rows[0]
    total = int(rows[0][2])
    assert total > 50  # every write of three buffers and three checkpoints, each in halves
    killed = {int(k): (int(rc), said) for k, rc, said in rows[1:-1]}
    targets = sorted(killed)
    boundaries = int(rows[0][1])  # three per file written (its first write, written, renamed), two per pruning
    assert boundaries >= 18 and {1, 2, 3, total - 1, total} <= set(targets), (boundaries, targets)
    assert len(targets) >= (boundaries + 10 if around else boundaries), targets
    checked = 0
    for k in targets:
        assert killed[k][0] == -signal.SIGKILL, (k, killed[k])
        out = tmp_path / f"k{k}"
        if not (out / "checkpoint.pt").exists():  # killed before the first checkpoint was whole
            continue
        checked += 1
        step = load_checkpoint(out / "checkpoint.pt").step  # the checkpoint is whole
        b = runfolder.buffer_for(out, step)
        assert b is not None, (k, step, sorted(os.listdir(out)))
        assert ReplayBuffer(cfg.buffer_size, 6, 3).load(b) == step, (k, step)
    assert checked >= len(targets) // 2
    # the resume of the middle one went on from the checkpoint's buffer, with no refill
    assert rows[-1] == ["resumed", "0", "False"], rows[-1]
    out = tmp_path / f"k{targets[len(targets) // 2]}"
    assert load_checkpoint(out / "checkpoint.pt").step == 400 and runfolder.buffers(out).keys() == {400}


def test_a_kill_at_any_write_resumes_with_the_buffer_of_the_checkpoints_step(tmp_path):
    """A kill at each point where the folder's state changes in kind: each file's first write, its
    end (written, not yet renamed), its rename, and each side of a pruning."""
    _check_kills(tmp_path, around=False)


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_a_kill_at_each_boundary_of_a_run_resumes_with_the_buffer_of_the_checkpoints_step(tmp_path):
    """The same boundaries, the points either side of each, and points spread over the chunks
    written in between (bench/slow_tests.py runs it)."""
    _check_kills(tmp_path, around=True)


# ------------------------------------------------------------------ 5. well-formed but wrong checkpoints
def _nan_weight(d):
    sd = d["models"]["sac"]
    k = next(k for k, v in sd.items() if v.is_floating_point())
    sd[k] = sd[k].clone()
    sd[k].view(-1)[0] = float("nan")


def _wrong_history(d):
    d["history"]["probs"]["s2r"] = torch.zeros(len(d["history"]["step"]), 99)


WRONG = {
    "missing counters.step": (lambda d: d["counters"].pop("step"), "counters is missing step"),
    "eval None": (lambda d: d.update(eval=None), "eval must be a dict"),
    "eval a string": (lambda d: d.update(eval="good"), "eval must be a dict"),
    "models a string": (lambda d: d["models"].update(sac="weights"), "models.sac must be a dict"),
    "a weight a string": (lambda d: d["models"]["sac"].update({next(iter(d["models"]["sac"])): "w"}),
                          "must be a tensor"),
    "masks of another env": (lambda d: d["masks"]["greedy"].update(s2r=torch.ones(17)), "mask greedy/s2r has shape"),
    "history of another env": (_wrong_history, "history.probs.s2r has shape"),
    "history step a string": (lambda d: d["history"].update(step="0"), "history.step must be a tensor"),
    "NaN weights": (_nan_weight, "NaN or infinite"),
    "format_version True": (lambda d: d.update(format_version=True), "unknown format version"),
    "update_credit inf": (lambda d: d["counters"].update(update_credit=float("inf")), "update_credit"),
    "updates_per_step inf": (lambda d: d["config"].update(updates_per_step=float("inf")), "finite"),
    "a config field of another type": (lambda d: d["config"].update(steps="many"), "--steps must be of type int"),
    "hidden 2048": (lambda d: d["config"].update(hidden=2048), "weights do not match its config"),
    "threads 100000": (lambda d: d["config"].update(threads=100000), "--threads must be at most"),
    "labels of another length": (lambda d: d["env"].update(obs_labels=["x"]), "labels that do not match"),
    "obs_dim of another env": (lambda d: d["env"].update(obs_dim=17), "labels that do not match"),
    "an rng state of garbage": (lambda d: d["rng"].update(torch=torch.zeros(3, dtype=torch.uint8)), "random generator"),
    "probs outside [0, 1]": (lambda d: d["masks"]["probs"].update(s2r=d["masks"]["probs"]["s2r"] + 2), "in [0, 1]"),
    "an optimizer state of another shape": (
        lambda d: d["optimizers"]["actor"]["state"][0].update(exp_avg=torch.zeros(3)), "optimizers.actor.state[0]"),
}


@pytest.fixture(scope="module")
def wrong(tmp_path_factory, tiny_checkpoint):
    root = tmp_path_factory.mktemp("wrong")
    out = {}
    for name, (mutate, words) in WRONG.items():
        data = torch.load(tiny_checkpoint, weights_only=True)
        mutate(data)
        p = root / name.replace(" ", "_").replace(",", "") / "checkpoint.pt"
        save_atomic(data, p)
        out[name] = (p, words)
    return out


@pytest.mark.parametrize("name", list(WRONG))
def test_a_wrong_checkpoint_is_refused_in_one_line(wrong, name):
    p, words = wrong[name]
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(p)
    msg = str(e.value)
    assert "\n" not in msg and str(p) in msg and words in msg, msg


WRONG_CHECKPOINT_COMMANDS = [["info", "{p}"], ["graph", "{p}", "-o", "{d}/g.json"],
                             ["replay", "{p}", "--save", "{d}/r.rrd", "--no-render", "--max-steps", "3"],
                             ["figure", "{p}", "-o", "{d}/f.json"], ["train", "--resume", "{p}", "--steps", "10000"]]


@pytest.fixture(scope="module")
def wrong_checkpoint_runs(wrong, tmp_path_factory):
    cases = [(i,
              name) for i in range(len(WRONG_CHECKPOINT_COMMANDS)) for name in ("missing counters.step", "NaN weights")]
    cmds = [[a.format(p=wrong[name][0], d=wrong[name][0].parent) for a in WRONG_CHECKPOINT_COMMANDS[i]]
            for i, name in cases]
    return dict(zip(cases, run_many(cmds, tmp_path_factory.mktemp("wrong-io"))))


@pytest.mark.parametrize("cmd", range(len(WRONG_CHECKPOINT_COMMANDS)), ids=[c[0] for c in WRONG_CHECKPOINT_COMMANDS])
def test_every_command_refuses_a_wrong_checkpoint_in_one_line(wrong, wrong_checkpoint_runs, cmd):
    for name in ("missing counters.step", "NaN weights"):
        one_line_error(wrong_checkpoint_runs[cmd, name], str(wrong[name][0]))


def test_a_zip_bomb_and_a_huge_config_are_refused_before_they_cost_anything(tmp_path, tiny_checkpoint):
    import zipfile

    bomb = tmp_path / "bomb.pt"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as z:
        with z.open("archive/data.pkl", "w", force_zip64=True) as f:
            block = b"\0" * (1 << 20)
            for _ in range(400):  # 400 MiB of zeros in a file of about 400 KB
                f.write(block)
    assert bomb.stat().st_size < 2 << 20
    code = textwrap.dedent("""
        import sys
        from grd_viz.learn.runstate import load_checkpoint
        from grd_viz.errors import CheckpointError
        for p in sys.argv[1:]:
            try:
                load_checkpoint(p)
            except CheckpointError as e:
                print(e)
        # this process's peak (VmHWM, KiB; ru_maxrss would carry the forking test runner's over exec)
        print(next(l.split()[1] for l in open("/proc/self/status") if l.startswith("VmHWM")))
    """)
    data = torch.load(tiny_checkpoint, weights_only=True)
    data["config"]["hidden"] = 4096  # the largest a config may have: 100s of MB of models, were they built
    save_atomic(data, tmp_path / "huge.pt")
    r = subprocess.run([sys.executable, "-c", code, str(bomb), str(tmp_path / "huge.pt")], capture_output=True,
                       text=True, timeout=120)
    lines = r.stdout.strip().splitlines()
    assert "declares 400 MiB of data" in lines[0] and "weights do not match its config" in lines[1], r.stdout + r.stderr
    # KiB: the import of torch alone is about 400 MiB
    assert int(lines[2]) < 1_000_000, f"peak memory {int(lines[2]) // 1024} MiB"


# ------------------------------------------------------------------ 6. the dashboard and metrics lines
def test_one_bad_file_never_takes_the_dashboard_down(tmp_path, monkeypatch, tiny_checkpoint, wrong):
    from streamlit.testing.v1 import AppTest

    root = tmp_path / "runs"
    shutil.copytree(Path(tiny_checkpoint).parent, root / "good")
    for name in ("missing counters.step", "NaN weights", "eval a string"):
        shutil.copytree(wrong[name][0].parent, root / name.replace(" ", "_"))
    (root / "mem.pt").symlink_to("/proc/self/mem")
    (root / "loop").symlink_to(root)  # a folder link back up: found once, not forever
    monkeypatch.setenv("GRD_VIZ_FOLDER", str(root))
    at = AppTest.from_file(APP, default_timeout=120)
    at.run()
    assert not at.exception
    good, bad = at.dataframe[0].value, at.dataframe[1].value
    assert len(good) == 1 and len(bad) == 4, bad
    for page in ("graph", "masks", "rewards", "compare", "training"):
        at.switch_page(f"views/{page}.py").run()
        assert not at.exception, page


def test_the_sidebar_folder_stays_under_the_start_folder(tmp_path, monkeypatch, tiny_checkpoint):
    from streamlit.testing.v1 import AppTest

    root = tmp_path / "mine"
    shutil.copytree(Path(tiny_checkpoint).parent, root / "a" / "run")
    secret = tmp_path / "secret"
    shutil.copytree(Path(tiny_checkpoint).parent, secret / "run")
    monkeypatch.setenv("GRD_VIZ_FOLDER", str(root))
    at = AppTest.from_file(APP, default_timeout=120)
    at.run()
    at.sidebar.text_input(key="folder").set_value(str(secret)).run()
    assert not at.exception and any("outside" in w.value and "--any-folder" in w.value for w in at.sidebar.warning)
    assert at.session_state["chosen"].startswith(str(root))  # still the start folder's runs
    at.sidebar.text_input(key="folder").set_value(str(root / "a" / ".." / ".." / "secret")).run()
    assert at.session_state["chosen"].startswith(str(root))
    at.sidebar.text_input(key="folder").set_value(str(root / "a")).run()  # a folder under it is fine
    assert not at.sidebar.warning and at.session_state["chosen"] == str(root / "a" / "run" / "checkpoint.pt")
    monkeypatch.setenv("GRD_VIZ_ANY_FOLDER", "1")
    at = AppTest.from_file(APP, default_timeout=120)
    at.run()
    at.sidebar.text_input(key="folder").set_value(str(secret)).run()
    assert at.session_state["chosen"] == str(secret / "run" / "checkpoint.pt")


GARBAGE = [b"not json at all", b"\xff\xfe\x00 bytes that are not utf-8", b'["a", "list"]', b'{"kind": 3, "step": 1}',
           b'{"kind": "train", "step": "ten"}', b'{"kind": "eval", "step": 150, "eval_return": "high"}', b"NaN", b"{"]


def test_garbage_metrics_lines_are_skipped_and_counted_and_resume_goes_on(tmp_path, monkeypatch):
    from streamlit.testing.v1 import AppTest

    from grd_viz.view.catalog import metrics_file

    cfg = tiny_config(tmp_path, steps=200, eval_every=100, checkpoint_every=200)
    train(cfg)
    run = Path(cfg.out)
    good = len(metrics_file(run).records)
    with open(run / "metrics.jsonl", "ab") as f:
        f.write(b"\n".join(GARBAGE) + b"\n")
    mf = metrics_file(run)
    # the eval of step 150 stays, its return dropped
    assert mf.skipped == len(GARBAGE) - 1 and len(mf.records) == good + 1
    assert mf.records[-1]["step"] == 150 and "eval_return" not in mf.records[-1]
    monkeypatch.setenv("GRD_VIZ_FOLDER", str(tmp_path))
    at = AppTest.from_file(APP, default_timeout=120)
    at.run()
    at.switch_page("views/training.py").run()
    assert not at.exception and any(f"{len(GARBAGE) - 1} line(s)" in w.value for w in at.warning)
    r = cli("train", "--resume", str(run / "checkpoint.pt"), "--steps", "300")
    assert r.returncode == 0, r.stderr
    assert metrics_file(run).skipped == 0 and max(x["step"] for x in metrics_file(run).records) == 300


# ------------------------------------------------------------------ 7. bad numbers, bad folders
REFUSALS = [
    (["train", "--env", SYN, "--threads", "100000"], "--threads must be at most"),
    (["train", "--env", SYN, "--threads", "1000"], "cores"),
    (["train", "--env", SYN, "--buffer-size", "1e12"], "invalid int value"),
    (["train", "--env", SYN, "--buffer-size", "900000000"], "GiB"),
    (["train", "--env", SYN, "--hidden", "1000000"], "--hidden must be at most 4096"),
    (["train", "--env", SYN, "--updates-per-step", "inf"], "--updates-per-step must be a finite number"),
    (["train", "--env", SYN, "--lr", "nan"], "--lr must be a finite number"),
    (["train", "--env", SYN, "--seed", "-1"], "--seed must be in"),
    (["train", "--env", SYN, "--sparsity", "1", "1", "1", "1", "inf"], "--sparsity"),
    (["figure", "--seed", "-1"], "must be >= 0"),
    (["replay", "--seed", "-2"], "must be >= 0"),
    (["replay", "--width", "100000"], "--width must be in 1..4096"),
    (["graph", "-k", "100000"], "K must be in 1..32"),
    (["train", "--env", SYN, "--out", "/etc/hostname"], "is a file"),
    (["train", "--env", SYN, "--out", "/etc/hostname/run"], "lies under /etc/hostname"),
    (["train", "--env", SYN, "--out", "/proc/no/run"], "cannot be created"),
    (["train", "--env", "evilmod:Foo-v0", "--env-module", "not a module"], "not a Python module name"),
]


@pytest.fixture(scope="module")
def refusals(tmp_path_factory):
    """Each of REFUSALS run once, in a folder of its own (one forked process each)."""
    root = tmp_path_factory.mktemp("refusals")
    folders = [root / f"case{i}" for i in range(len(REFUSALS))]
    for f in folders:
        f.mkdir()
    return list(zip(run_many([args for args, _ in REFUSALS], root / "io", cwd=folders, timeout=120), folders))


@pytest.mark.parametrize("case", range(len(REFUSALS)), ids=[" ".join(a) for a, _ in REFUSALS])
def test_bad_numbers_and_folders_are_one_line_refusals(refusals, case):
    r, folder = refusals[case]
    one_line_error(r, REFUSALS[case][1])
    assert not (folder / "runs").exists()  # refused before any work


# ------------------------------------------------------------------ 8. a serving replay stopped by a signal
def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL])
def test_a_serving_replay_stopped_by_a_signal_takes_its_server_with_it(tiny_checkpoint, sig):
    """kill -9 included: the server is told by the kernel when its parent dies (PR_SET_PDEATHSIG)."""
    from grd_viz.view.rerun_io import _answers, _wait_listening

    port, web = _free_port(), _free_port()
    proc = subprocess.Popen([*CLI, "replay", str(tiny_checkpoint), "--serve", "--port", str(port), "--web-port",
                             str(web),
                             "--no-render"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_listening("127.0.0.1", port, 60), "the server never listened"
        proc.send_signal(sig)
        proc.communicate(timeout=60)
        deadline = time.time() + 10
        while time.time() < deadline and _answers("127.0.0.1", port, 0.2):
            time.sleep(0.2)
        assert not _answers("127.0.0.1", port, 0.5) and not _answers("127.0.0.1", web, 0.5), "the server outlived it"
    finally:
        proc.kill()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_signal_that_lands_in_a_del_still_ends_the_serving_wait():
    """Python swallows an exception raised in ``__del__`` (Rerun's blueprint stream is deleted while
    the sink opens): the SIGTERM that lands there must still end the wait for the viewer."""
    from grd_viz.cli.common import termination_as_interrupt
    from grd_viz.process import check_interrupt, interrupted
    from grd_viz.view.rerun_io import Opened, wait_while_serving

    class SwallowsTheSignal:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            deadline = time.time() + 5
            while time.time() < deadline:  # the handler runs here; Python drops its KeyboardInterrupt
                pass

    server = subprocess.Popen(["sleep", "60"])
    try:
        with termination_as_interrupt():
            SwallowsTheSignal()
            assert interrupted()
            start = time.time()
            wait_while_serving(Opened(rec=None, sink=None, server=server, viewer_url="http://x"))
            assert time.time() - start < 3 and server.poll() is not None, "the wait outlived the signal"
            with pytest.raises(KeyboardInterrupt):
                check_interrupt()
        assert not interrupted()  # the next command starts clean
    finally:
        server.kill()


# ------------------------------------------------------------------ 10. what resume promises
def test_a_mid_episode_checkpoint_resumes_as_documented(tmp_path):
    """The synthetic env's episodes are 50 steps: a checkpoint at 225 is mid-episode. The resumed
    run drops that unfinished episode from the episode table (its 25 steps stay as transitions)
    and starts a fresh one; the buffer is the checkpoint's."""
    cfg = tiny_config(tmp_path, steps=225, checkpoint_every=225, eval_every=225)
    train(cfg)
    ck = load_checkpoint(Path(cfg.out) / "checkpoint.pt")
    assert ck.counters.episodes == 4
    train(tiny_config(tmp_path, steps=300, checkpoint_every=300, eval_every=300), resume=ck.path)
    recs = json.loads("[" + ",".join((Path(cfg.out) / "metrics.jsonl").read_text().split("\n")[:-1]) + "]")
    eps = [r for r in recs if r["kind"] == "episode"]
    assert [r["step"] for r in eps] == [50, 100, 150, 200, 275]  # the episode begun at 200 is not finished at 250
    assert load_checkpoint(ck.path).counters.episodes == 5  # finished ones: 4 + the one ended at 275


# ------------------------------------------------------------------ 9. runs that share the machine
def test_runs_share_the_cores_and_a_killed_run_stops_counting(tmp_path):
    """A run alone takes every core; beside another it takes half; a run given --threads keeps
    them and is counted; a killed run's stale entry is dropped. (bench/sharing.py measures
    what this is for: two runs on 2 cores at 1.2x one alone, where both on every core got 0.17x.)"""
    import torch

    from grd_viz.learn.cores import CoreShare

    before = torch.get_num_threads()
    try:
        a = CoreShare(0, folder=tmp_path, cores=4).join()
        assert a.threads == 4
        b = CoreShare(0, folder=tmp_path, cores=4).join()
        assert b.threads == 2 and a.poll(force=True) == 2
        fixed = CoreShare(3, folder=tmp_path, cores=4).join()
        assert fixed.poll(force=True) == 3 and a.poll(force=True) == 1  # 4 cores // 3 runs
        fixed.leave()
        b.leave()
        assert a.poll(force=True) == 4
        code = (f"from grd_viz.learn.cores import CoreShare; import os, signal; "
                f"CoreShare(0, folder=__import__('pathlib').Path({str(tmp_path)!r}), cores=4).join(); "
                f"os.kill(os.getpid(), signal.SIGKILL)")
        assert subprocess.run([sys.executable, "-c", code]).returncode == -signal.SIGKILL
        assert len(list(tmp_path.glob("*.run"))) == 2  # the killed run's file is still there
        assert a.poll(force=True) == 4 and len(list(tmp_path.glob("*.run"))) == 1  # and is recognised as stale
        a.leave()
    finally:
        torch.set_num_threads(before)
