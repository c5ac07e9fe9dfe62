"""Child processes that never outlive grd-viz: a server or trainer it starts is told to stop when
the process that started it dies, by any means (kill -9 included), through Linux's
``PR_SET_PDEATHSIG``."""

from __future__ import annotations

import signal
from contextlib import contextmanager

PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """A ``preexec_fn``: the child gets ``sig`` when its parent dies (Linux; elsewhere a no-op)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, int(sig))
    except (OSError, AttributeError):
        pass


@contextmanager
def signal_handlers(signals, handler):
    """``handler`` for each of ``signals`` inside the block, the previous handlers restored after.
    Off the main thread (where Python cannot set handlers) the signals keep theirs; the block's
    value is the signals it did set."""
    old = {}
    for sig in signals:
        try:
            old[sig] = signal.signal(sig, handler)
        except (ValueError, OSError):  # not the main thread, or no such signal here
            break
    try:
        yield tuple(old)
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
