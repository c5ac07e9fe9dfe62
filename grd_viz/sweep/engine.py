"""Running a sweep's trials as Ray tasks: a local Ray on this machine by default, or an existing
cluster with ``address``. Each task runs one ``grd-viz train`` process for one trial's folder
(new, resumed from its checkpoint, or skipped when finished) and returns its exit status; the
driver shows one progress line for the whole sweep, read from the trials' metrics.jsonl.

Ray is an optional extra (``pip install -e ".[sweep]"``); only this module imports it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import socket
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from grd_viz.config import as_flags
from grd_viz.errors import GrdVizError
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.store import runfolder
from grd_viz.store.atomic import write_atomic
from grd_viz.sweep.spec import MANIFEST, SweepSpec, Trial

STARTED = ".sweep-started"  # a trial folder's marker: the task of this sweep run has started
LOG = "train.log"
#: may differ from a trial's checkpoint on resume: they change when and where a run writes, not what it learns
FREE_FIELDS = ("steps", "threads", "progress", "out", "checkpoint_every", "device")


def _import_ray():
    try:
        import ray
    except ImportError:
        raise GrdVizError('grd-viz sweep runs on Ray: pip install -e ".[sweep]" (or pip install ray)') from None
    return ray


def threads_for(cpus_per_trial: float) -> int:
    return max(1, int(cpus_per_trial))


@dataclass
class TrialState:
    trial: Trial
    how: str                 # new, resume, done
    from_step: int = 0
    status: str = "queued"   # queued, running, done, failed, skipped
    rc: int | None = None
    step: int = 0
    sps: float = 0.0
    best: float | None = None
    _offset: int = 0

    @property
    def folder(self) -> Path:
        return Path(self.trial.config.out)


def plan(trials: list[Trial]) -> list[TrialState]:
    """Each trial's state from its folder: ``done`` (a checkpoint at its steps), ``resume`` (an
    earlier checkpoint of the same config) or ``new``. A folder holding a run of another config is
    refused: the sweep would lose it."""
    out = []
    for t in trials:
        ck = Path(t.config.out) / runfolder.CHECKPOINT
        if not ck.exists():
            out.append(TrialState(t, "new"))
            continue
        try:
            c = load_checkpoint(ck)
        except GrdVizError:
            out.append(TrialState(t, "new"))  # unreadable: started again (--overwrite)
            continue
        mine, theirs = t.config.to_dict(), c.config.to_dict()
        diff = [k for k in mine if k not in FREE_FIELDS and mine[k] != theirs.get(k)]
        if diff:
            k = diff[0]
            raise GrdVizError(f"{t.config.out} holds a run of another config ({k}: {theirs.get(k)!r} there, "
                              f"{mine[k]!r} in this sweep): give the sweep another --out, or move that folder")
        how = "done" if c.step >= t.config.steps else "resume"
        out.append(TrialState(t, how, c.step, status="skipped" if how == "done" else "queued", step=c.step))
    return out


def command(state: TrialState, threads: int, env_modules: list[str] = ()) -> list[str]:
    t = state.trial
    trusted = [x for m in env_modules for x in ("--env-module", m)]
    base = [sys.executable, "-m", "grd_viz.cli", "train", "--no-progress", "--threads", str(threads), *trusted]
    if state.how == "resume":
        return [*base, "--resume", str(state.folder / runfolder.CHECKPOINT), "--steps", str(t.config.steps)]
    flags = as_flags(dataclasses.replace(t.config, threads=threads, progress=False))
    again = ["--overwrite"] if runfolder.holds_run(state.folder) else []
    return [sys.executable, "-m", "grd_viz.cli", "train", "--out", str(state.folder), *flags, *trusted, *again]


def trial_env(env: dict, gpus: float, assigned: str | None) -> dict:
    """The trainer's environment: the driver's, with the GPUs Ray gave the task (its worker's
    CUDA_VISIBLE_DEVICES) or, for a task given none, no GPU at all, so ``--device auto`` trains on
    the CPU rather than on a GPU Ray did not schedule."""
    return {**env, "CUDA_VISIBLE_DEVICES": assigned if gpus > 0 and assigned is not None else ""}


def _run_trial(cmd: list[str], folder: str, run_id: str, env: dict, gpus: float = 0.0) -> int:
    """The Ray task: one grd-viz train process, its output appended to the trial's train.log. A
    stop of the task (or of the sweep) reaches the trainer as SIGTERM: it writes its checkpoint."""
    import subprocess

    env = trial_env(env, gpus, os.environ.get("CUDA_VISIBLE_DEVICES"))

    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, STARTED), "w") as f:
        f.write(f"{run_id} {socket.gethostname()} {os.getpid()}\n")

    from grd_viz.process import (
        die_with_parent,  # the trainer goes when this worker goes (Linux)
    )

    with open(os.path.join(folder, LOG), "a") as log:
        log.write(f"== {' '.join(cmd)}\n")
        log.flush()
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, preexec_fn=die_with_parent)
        try:
            return p.wait()
        except BaseException:  # ray.cancel or the worker stopping: let the trainer checkpoint
            p.send_signal(signal.SIGTERM)
            try:
                return p.wait(60)
            except Exception:
                p.kill()
                raise


def _check_local_gpu(gpus: float) -> None:
    import torch

    if not torch.cuda.is_available():
        raise GrdVizError(f"--gpus-per-trial {gpus:g}: torch sees no GPU on this machine; pass --gpus-per-trial 0 "
                          f"to train every trial on the CPU")


def local_trainer(folder: Path) -> int | None:
    """The pid of the grd-viz train process holding ``folder``'s lock on this machine, or None."""
    try:
        pid = int((folder / runfolder.LOCK).read_text().split()[0])
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except (OSError, ValueError, IndexError):
        return None
    return pid if b"grd_viz.cli" in cmdline and str(folder).encode() in cmdline else None


def check_address(address: str) -> None:
    """A Ray address where nothing listens is refused in one line (Ray itself waits and retries)."""
    if address == "auto":
        return
    target = address.split("://", 1)[-1]
    host, sep, port = target.rpartition(":")
    if not sep or not port.isdigit():
        raise GrdVizError(f"--address {address!r}: write HOST:PORT (a Ray head's GCS port, 6379 by default) or "
                          f"ray://HOST:10001")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=3):
            pass
    except OSError as e:
        raise GrdVizError(f"--address {address}: nothing listens there ({e.strerror or e}); start a Ray head "
                          f"(ray start --head) or leave --address out for a local Ray") from None


def _read_new(state: TrialState) -> None:
    """Fold the trial's new metrics lines into its step, steps/s and best eval."""
    p = state.folder / runfolder.METRICS
    try:
        with open(p, "rb") as f:
            f.seek(state._offset)
            chunk = f.read()
    except OSError:
        return
    end = chunk.rfind(b"\n") + 1
    state._offset += end
    for line in chunk[:end].splitlines():
        try:
            r = json.loads(line)
        except ValueError:
            continue
        if not isinstance(r, dict):
            continue
        if r.get("kind") == "train" and isinstance(r.get("step"), int):
            state.step = r["step"]
            if isinstance(r.get("sps"), (int, float)):
                state.sps = float(r["sps"])
        elif r.get("kind") == "eval" and isinstance(r.get("eval_return"), (int, float)):
            state.best = r["eval_return"] if state.best is None else max(state.best, r["eval_return"])


@dataclass
class Progress:
    """One line for the whole sweep: trials done, running, failed, queued; steps/s; best eval."""

    states: list[TrialState]
    run_id: str
    stream: object = field(default_factory=lambda: sys.stderr)
    enabled: bool = True
    _last: str = ""
    _last_print: float = 0.0

    def poll(self) -> None:
        for s in self.states:
            if s.status == "queued":
                try:
                    if (s.folder / STARTED).read_text().split()[0] == self.run_id:
                        s.status = "running"
                except (OSError, IndexError):
                    pass
            if s.status in ("running", "done", "failed") or s.how != "new":
                _read_new(s)

    def line(self) -> str:
        count = {k: sum(s.status == k for s in self.states) for k in ("done", "skipped", "running", "failed", "queued")}
        sps = sum(s.sps for s in self.states if s.status == "running")
        best = max((s for s in self.states if s.best is not None), key=lambda s: s.best, default=None)
        text = (f"sweep: {len(self.states)} trials · {count['done'] + count['skipped']} done · {count['running']} "
                f"running · {count['failed']} failed · {count['queued']} queued · {sps:.1f} steps/s")
        if best is not None:
            text += f" · best eval {best.best:.1f} ({best.trial.name})"
        return text

    def show(self, force: bool = False) -> None:
        if not self.enabled:
            return
        text = self.line()
        tty = getattr(self.stream, "isatty", lambda: False)()
        now = time.monotonic()
        if tty:
            self.stream.write("\r" + text.ljust(len(self._last)))
            self.stream.flush()
        elif force or text.split(" · ")[:5] != self._last.split(" · ")[:5] or now - self._last_print > 30:
            print(text, file=self.stream, flush=True)
            self._last_print = now
        self._last = text

    def end(self) -> None:
        if self.enabled and getattr(self.stream, "isatty", lambda: False)():
            self.stream.write("\n")
            self.stream.flush()


def run_sweep(spec: SweepSpec, address: str | None = None, progress: bool = True, echo=print,
              poll_s: float = 2.0) -> list[TrialState]:
    """Check everything, write the manifest, run every unfinished trial as a Ray task, and return
    the trials' states. Raises GrdVizError (nothing started) for a bad grid, env or address."""
    trials = spec.trials()
    spec.check_envs(trials)
    if address:
        check_address(address)
    elif spec.gpus_per_trial > 0:
        _check_local_gpu(spec.gpus_per_trial)
    states = plan(trials)
    ray = _import_ray()
    spec.out.mkdir(parents=True, exist_ok=True)
    write_atomic(spec.out / MANIFEST, json.dumps(spec.manifest(trials), indent=1).encode())
    todo = [s for s in states if s.how != "done"]
    for s in states:
        echo(f"{s.trial.name}: {'finished, skipped' if s.how == 'done' else s.how}"
             + (f" from step {s.from_step}" if s.how == "resume" else ""))
    if not todo:
        return states
    threads = threads_for(spec.cpus_per_trial)
    import logging

    kw = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR, configure_logging=False)
    if address:
        echo(f"joining the Ray cluster at {address}")
        ray.init(address=address, **kw)
    else:  # "local": a Ray of its own, whatever else runs here (a `ray start` head, RAY_ADDRESS)
        # A worker that exits kills its child processes with SIGKILL by default; a trainer must get
        # the SIGTERM of PR_SET_PDEATHSIG instead, so that it writes the checkpoint of its step.
        ray.init(address="local", num_cpus=os.cpu_count() or 1, object_store_memory=80 * 2 ** 20,
                 _system_config={"kill_child_processes_on_worker_exit": False,
                                 "kill_child_processes_on_worker_exit_with_raylet_subreaper": False}, **kw)
    if address and spec.gpus_per_trial > 0 and not ray.cluster_resources().get("GPU", 0):
        ray.shutdown()
        raise GrdVizError(f"--gpus-per-trial {spec.gpus_per_trial:g}: the Ray cluster at {address} has no GPU; "
                          f"pass --gpus-per-trial 0 to train on its CPUs")
    task = ray.remote(num_cpus=spec.cpus_per_trial, num_gpus=spec.gpus_per_trial, max_retries=0)(_run_trial)
    run_id = uuid.uuid4().hex
    env = dict(os.environ)  # MuJoCo's GL backend as grd_viz.envs chose it
    refs = {task.remote(command(s, threads, spec.env_modules), str(s.folder), run_id, env, spec.gpus_per_trial): s
            for s in todo}
    bar = Progress(states, run_id, enabled=progress)
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=len(pending), timeout=poll_s)
            bar.poll()
            for r in ready:
                s = refs[r]
                try:
                    s.rc = ray.get(r)
                except Exception as e:  # the worker died (killed, out of memory): a failed trial
                    s.rc = -1
                    echo(f"{s.trial.name}: its Ray task failed ({type(e).__name__})")
                s.status = "done" if s.rc == 0 else "failed"
                _read_new(s)
                if not progress:  # the progress line says it otherwise
                    echo(f"{s.trial.name}: " + ("finished" if s.rc == 0 else f"failed (exit {s.rc}; see its {LOG})"))
                bar.show(force=True)
            bar.show()
    except KeyboardInterrupt:
        bar.end()
        echo("stopping: each running trial writes its checkpoint first (Ctrl-C again to stop at once)")
        remote = []
        for r in pending:  # a trainer on this machine gets SIGTERM straight away: it checkpoints and exits
            pid = local_trainer(refs[r].folder)
            if pid is not None:
                os.kill(pid, signal.SIGTERM)
            else:  # elsewhere (or not started): the task forwards the stop to its trainer
                remote.append(r)
        for r in remote:
            ray.cancel(r)
        ray.wait(pending, num_returns=len(pending), timeout=180)
        raise
    finally:
        bar.end()
        ray.shutdown()
    return states
