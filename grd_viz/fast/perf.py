"""Process-level settings that make the CPU training loop faster without changing its numbers."""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_MAX = 32 * 1024 * 1024   # glibc's upper bound for M_MMAP_THRESHOLD on 64-bit
_done = False


def keep_freed_memory() -> bool:
    """Make glibc's malloc reuse the few-MB activation buffers of every update instead of
    returning them to the OS and taking page faults on each fresh ``mmap`` (``bench/throughput.py``
    measures what that costs an update). Allocations up to 32 MB come from the
    heap, and freed heap memory is kept. Linux with glibc only; elsewhere a no-op.
    Returns whether the settings were applied."""
    global _done
    if _done or not sys.platform.startswith("linux"):
        return _done
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # musl or no libc: nothing to tune
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _done = bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_MAX)) and bool(mallopt(_M_TRIM_THRESHOLD, 2**31 - 1))
    return _done
