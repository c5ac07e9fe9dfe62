"""Many ``grd-viz`` command lines, each in a process of its own, for the price of one start.

One Python process imports the costly modules (torch, gymnasium, the CLI) once, then forks a child
per command line: the child changes to its folder, points its file descriptors 1 and 2 at files of
its own, runs what ``python -m grd_viz.cli`` runs (``main()``, then the exit handlers) and exits
with its status, so that its exit status, its output, an uncaught exception's traceback and a
signal's death are those of a command started on its own (the interpreter's teardown of every
module, which nothing observes, is skipped). The tests of a command's refusals run their many
command lines through it; the tests of
what a fresh interpreter imports (env modules, the import path) start real processes.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

_RUNNER = r'''
import atexit, json, os, sys, time, traceback
os.environ.setdefault("MUJOCO_GL", "egl")
import torch, gymnasium  # noqa: F401  the costly imports, paid once
import grd_viz.learn.trainer, grd_viz.learn.runstate, grd_viz.view.graph  # noqa: F401
from grd_viz.cli import main

jobs = json.loads(sys.stdin.read())
results = []
for job in jobs:
    out_path, err_path = job["out"], job["err"]
    sys.stdout.flush(); sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        for fd, path in ((1, out_path), (2, err_path)):
            f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(f, fd); os.close(f)
        if job["cwd"]:
            os.chdir(job["cwd"])
            sys.path[0] = job["cwd"]  # as ``python -m`` puts its folder first
        os.environ.update(job["env"])
        sys.argv = ["grd_viz.cli", *job["args"]]
        try:
            rc = main(job["args"])
        except SystemExit as e:  # argparse's refusals, and sys.exit(text)
            if isinstance(e.code, str):
                print(e.code, file=sys.stderr)
            rc = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        except BaseException:
            traceback.print_exc()
            rc = 1
        atexit._run_exitfuncs()  # what an interpreter's exit runs, without its teardown of every module
        sys.stdout.flush(); sys.stderr.flush()
        os._exit(rc)
    deadline = time.time() + job["timeout"]
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.time() > deadline:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            status = None
            break
        time.sleep(0.01)
    if status is None:
        rc = None
    else:
        rc = -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
    results.append(rc)
print(json.dumps(results))
'''


def run_many(commands: list[list[str]], tmp_path: Path, cwd: list[Path | None] | None = None,
             env: dict[str, str] | None = None, timeout: float = 300) -> list[subprocess.CompletedProcess]:
    """Run each command line (the arguments after ``grd-viz``) in a forked child; ``cwd``: a folder
    per command (None: this one). A child that runs past ``timeout`` seconds is killed and fails."""
    cwd = cwd or [None] * len(commands)
    tmp_path.mkdir(parents=True, exist_ok=True)
    jobs = [{"args": [str(a) for a in args], "cwd": str(c) if c else None, "env": env or {}, "timeout": timeout,
             "out": str(tmp_path / f"cmd{i}.out"), "err": str(tmp_path / f"cmd{i}.err")}
            for i, (args, c) in enumerate(zip(commands, cwd))]
    r = subprocess.run([sys.executable, "-c", _RUNNER], input=json.dumps(jobs), capture_output=True, text=True,
                       timeout=timeout * len(jobs) + 120)
    assert r.returncode == 0, r.stderr[-3000:]
    codes = json.loads(r.stdout.strip().splitlines()[-1])
    done = []
    for job, rc in zip(jobs, codes):
        assert rc is not None, f"grd-viz {' '.join(job['args'])} ran past {timeout} s"
        done.append(subprocess.CompletedProcess(["grd-viz", *job["args"]], rc, Path(job["out"]).read_text(),
                                                Path(job["err"]).read_text()))
    return done
