"""Training runs on one machine share its cores instead of fighting over them.

torch's OpenMP threads spin while they wait for work. One run alone gains from that; two runs
that each use every core spin against each other's preempted threads and together go several
times slower than one. So every ``grd-viz train`` registers itself here (a file it holds an
``flock`` on, in a folder per user under the temporary folder), and a run whose ``--threads`` is 0
(the default) uses ``cores // runs alive`` threads, rechecked every few seconds. A run alone
keeps every core; a run given ``--threads`` keeps what it was given and is counted by the others.
The kernel drops a killed run's lock, so a stale file is recognised and removed.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
import time
from pathlib import Path

import torch

CHECK_EVERY_S = 2.0


def registry() -> Path:
    return Path(tempfile.gettempdir()) / f"grd-viz-runs-{os.getuid()}"


class CoreShare:
    """This process's entry among the runs sharing the machine."""

    def __init__(self, threads: int = 0, folder: Path | None = None, cores: int | None = None):
        self.fixed = threads  # > 0: the user's --threads, never changed
        self.folder = folder or registry()
        self.cores = cores or os.cpu_count() or 1
        self._fd: int | None = None
        self._name: str | None = None
        self._next = 0.0
        self.threads = threads or torch.get_num_threads()

    def join(self) -> CoreShare:
        try:
            self.folder.mkdir(mode=0o700, exist_ok=True)
            tmp = self.folder / f".{os.getpid()}.{time.monotonic_ns()}"
            fd = os.open(tmp, os.O_RDWR | os.O_CREAT, 0o600)
            fcntl.flock(fd, fcntl.LOCK_EX)  # locked before it gets the name others count
            name = self.folder / f"{os.getpid()}.{time.monotonic_ns()}.run"
            os.replace(tmp, name)
        except OSError:  # no writable temporary folder: run as if alone
            return self
        self._fd, self._name = fd, str(name)
        self.poll(force=True)
        return self

    def alive(self) -> int:
        """Runs holding their lock now (this one included); stale files are removed."""
        n = 1
        try:
            entries = list(self.folder.glob("*.run"))
        except OSError:
            return n
        for p in entries:
            if str(p) == self._name:
                continue
            try:
                fd = os.open(p, os.O_RDONLY)
            except OSError:
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                n += 1
            else:  # nobody holds it: its run is gone
                p.unlink(missing_ok=True)
            finally:
                os.close(fd)
        return n

    def poll(self, force: bool = False) -> int:
        """Every few seconds: set torch's threads to this run's share. Returns the threads."""
        now = time.monotonic()
        if self.fixed or self._fd is None or (not force and now < self._next):
            return self.threads
        self._next = now + CHECK_EVERY_S
        want = max(1, self.cores // self.alive())
        if want != self.threads or force:
            torch.set_num_threads(want)
            self.threads = want
        return self.threads

    def leave(self) -> None:
        if self._fd is not None:
            if self._name:
                Path(self._name).unlink(missing_ok=True)
            os.close(self._fd)
            self._fd = self._name = None
