"""Processes and signals: a server or trainer grd-viz starts is told to stop when the process that
started it dies, by any means (kill -9 included), through Linux's ``PR_SET_PDEATHSIG``; and the
signals that end a command, as Ctrl-C does, without one being lost on the way."""

from __future__ import annotations

import signal
import sys
import threading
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


_INTERRUPTED = threading.Event()


def _raise_interrupt(signum, frame):
    _INTERRUPTED.set()
    raise KeyboardInterrupt


@contextmanager
def interrupt_on(signals):
    """Each of ``signals`` raises KeyboardInterrupt inside the block, as Ctrl-C does, and is
    remembered: one that lands where Python swallows exceptions (a ``__del__``, as Rerun's streams
    run while they send a blueprint) still ends the command at its next :func:`check_interrupt`."""
    _INTERRUPTED.clear()
    hook = sys.unraisablehook

    def quiet(unraisable):  # the swallowed interrupt is not the user's business: no traceback for it
        if not (isinstance(unraisable.exc_value, KeyboardInterrupt) and _INTERRUPTED.is_set()):
            hook(unraisable)

    sys.unraisablehook = quiet
    try:
        with signal_handlers(signals, _raise_interrupt) as done:
            yield done
    finally:
        sys.unraisablehook = hook
        _INTERRUPTED.clear()


def interrupted() -> bool:
    """Whether a signal of :func:`interrupt_on` arrived (raised or swallowed)."""
    return _INTERRUPTED.is_set()


def check_interrupt() -> None:
    """Raise KeyboardInterrupt if a signal of :func:`interrupt_on` arrived: the place a long loop
    looks, so that one swallowed on the way is not lost."""
    if _INTERRUPTED.is_set():
        raise KeyboardInterrupt
