"""A training run's folder, and the rules that keep a run from being lost::

    checkpoint.pt         the checkpoint (grd_viz.store.checkpoint), replaced atomically
    buffer-<step>.npz     the replay buffer of the checkpoint's step, for --resume
    metrics.jsonl         one JSON line per logging interval, evaluation and episode
    run.lock              held by the one process that trains here

- **No silent overwrite.** A folder that holds a run is trained into again only by resuming it
  (``--resume``) or by asking to replace it (``--overwrite``, which removes just the files above).
- **One writer.** ``run.lock`` is an ``flock``: the kernel drops it when its process dies (even
  by kill -9), so a lock file left by a killed run is no obstacle, and a live one is.
- **Buffer and checkpoint commit as one.** The buffer of step S is written under its own name
  before the checkpoint of step S replaces that of the step before; the older buffer is removed
  only after that. A kill at any instant leaves a checkpoint whose buffer is beside it.
"""

from __future__ import annotations

import fcntl
import os
import re
from pathlib import Path

from grd_viz.errors import GrdVizError

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.jsonl"
LOCK = "run.lock"
_BUFFER_RE = re.compile(r"buffer-(\d+)\.npz")


def buffer_path(run_dir: str | os.PathLike, step: int) -> Path:
    return Path(run_dir) / f"buffer-{int(step)}.npz"


def buffers(run_dir: str | os.PathLike) -> dict[int, Path]:
    """The step-named buffers in ``run_dir``, by step."""
    out = {}
    d = Path(run_dir)
    if d.is_dir():
        for p in d.iterdir():
            m = _BUFFER_RE.fullmatch(p.name)
            if m:
                out[int(m.group(1))] = p
    return out


def buffer_for(run_dir: str | os.PathLike, step: int) -> Path | None:
    """The buffer file written with the checkpoint of ``step``, if it is there."""
    p = buffer_path(run_dir, step)
    return p if p.is_file() else None


def prune_buffers(run_dir: str | os.PathLike, keep: int | None) -> None:
    """Remove every buffer but the one of step ``keep`` (after its checkpoint is written)."""
    for step, p in buffers(run_dir).items():
        if step != keep:
            p.unlink(missing_ok=True)


def has_logged(run_dir: str | os.PathLike) -> bool:
    """Whether the run's metrics.jsonl holds a line (its loop has run)."""
    try:
        return (Path(run_dir) / METRICS).stat().st_size > 0
    except OSError:
        return False


def holds_run(run_dir: str | os.PathLike) -> bool:
    """Whether the folder holds anything of a run: a checkpoint, a buffer or a logged line (a run
    stopped while it was still setting up leaves only an empty metrics.jsonl, and nothing to lose)."""
    d = Path(run_dir)
    return (d / CHECKPOINT).exists() or has_logged(d) or bool(buffers(d))


def clear_run(run_dir: str | os.PathLike) -> None:
    """``--overwrite``: remove the run's own files (nothing else in the folder)."""
    d = Path(run_dir)
    for name in (CHECKPOINT, METRICS, CHECKPOINT + ".tmp", METRICS + ".tmp"):
        (d / name).unlink(missing_ok=True)
    for p in list(buffers(d).values()) + list(d.glob("buffer-*.npz.tmp")):
        p.unlink(missing_ok=True)


def prepare(run_dir: str | os.PathLike) -> Path:
    """Create the run folder, or say in one line why it cannot be (a file in the way, no rights)."""
    d = Path(run_dir)
    for parent in [d, *d.parents]:
        if parent.exists() and not parent.is_dir():
            what = "is a file" if parent == d else f"lies under {parent}, which is a file"
            raise GrdVizError(f"--out {d} {what}: pass a folder")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise GrdVizError(f"--out {d} cannot be created ({e.strerror}): pass a folder you can write") from None
    if not os.access(d, os.W_OK | os.X_OK):
        raise GrdVizError(f"--out {d} is not writable: pass a folder you can write")
    return d


def free_bytes(folder: str | os.PathLike) -> int | None:
    """Free space on the filesystem of ``folder`` for this user (None if it cannot be read)."""
    import shutil

    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def _mb(n: float) -> str:
    return f"{n / 2**20:.2f} MB"


def _with_margin(need: int) -> int:
    """A write's size and what a filesystem takes beside it (blocks, the zip's directory)."""
    return int(need * 1.02) + (64 << 10)


def _resume_hint(run_dir: Path, last_step: int | None) -> str:
    if last_step is None:
        return "nothing of this run was lost but its steps so far: free space, then start it again"
    return (f"its last checkpoint (step {last_step}) is whole: free space, then resume with "
            f"grd-viz train --resume {run_dir / CHECKPOINT}")


def check_space(run_dir: str | os.PathLike, need: int, what: str, last_step: int | None) -> None:
    """Refuse, before a byte is written, a write of ``need`` bytes that the disk cannot hold."""
    free, need = free_bytes(run_dir), _with_margin(need)
    if free is not None and free < need:
        raise GrdVizError(f"{run_dir}: no room for {what}: it needs about {_mb(need)}, {_mb(free)} are free; "
                          f"{_resume_hint(Path(run_dir), last_step)}")


def write_failed(run_dir: str | os.PathLike, err: BaseException, what: str, need: int | None,
                 last_step: int | None) -> GrdVizError:
    """The one-line error of a write that failed midway (the disk filled, the folder went away)."""
    import errno

    free = free_bytes(run_dir)
    need = None if need is None else _with_margin(need)
    full = getattr(err, "errno", None) in (errno.ENOSPC, errno.EDQUOT) or (free is not None and need is not None
                                                                          and free < need)
    why = (f"the disk is full ({_mb(free or 0)} free, about {_mb(need or 0)} needed)" if full else
           (getattr(err, "strerror", None) or str(err).splitlines()[0] if str(err) else type(err).__name__))
    return GrdVizError(f"{run_dir}: writing {what} failed: {why}; {_resume_hint(Path(run_dir), last_step)}")


class RunLock:
    """An exclusive, non-blocking ``flock`` on ``run_dir/run.lock`` for as long as it is held."""

    def __init__(self, run_dir: str | os.PathLike):
        self.path = Path(run_dir) / LOCK
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise GrdVizError(f"{self.path}: cannot create the run's lock file ({e.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise GrdVizError(f"{self.path.parent} is in use by another grd-viz train (pid {holder}): wait for it "
                              f"to finish, or pass another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
