"""``torch.compile`` for the hand-written updates, with a fallback that never stops a run.

The SAC update (:mod:`grd_viz.fast.sac_grads`) and GRD's generative model step
(:mod:`grd_viz.fast.grd_grads`) are written as pure functions that return gradients. A
:class:`CompiledPart` runs such a function through inductor while its owner's ``compiled`` flag
holds (``TrainConfig.compile``); the first failure (no C++ compiler, an unsupported op) is said
once on stderr, turns the owner's flag off and the function runs eagerly from then on. A bug in
the function itself fails eagerly too, so it is not hidden.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable
from typing import Any

import torch

from grd_viz.fast import gemm

HAND_GRADS = True
"""The one switch of the speed layer: whether ``SAC.update`` and a compiled ``GRD.update`` use the
hand-written gradients (else both take their autograd reference)."""

WHOLE = True
"""Whether a compiled update is one program (its parts, the Adam steps and the Polyak step
together); else its parts are compiled and the Adam steps run between them (``adam_step``).
``bench/throughput.py`` times the two side by side."""

# inductor's own lowering calls a torch helper it has deprecated: not the user's to act on
warnings.filterwarnings("ignore", message=r"`torch\._prims_common\.check` is deprecated", category=FutureWarning)


def _serial_reductions() -> bool:
    """Keep inductor's C++ kernels from splitting a reduction loop across threads: a split sums in
    per-thread chunks whose bounds move with the thread count, so the same update would round
    differently at 1 and 2 threads. The loops around reductions, and every elementwise loop, stay
    parallel. False if this torch's inductor has no such loop nest (then the thread count shows in
    the last bits, as it would without the patch)."""
    try:
        from torch._inductor.codegen import cpp
    except ImportError:  # pragma: no cover - inductor is part of torch
        return False
    nest = getattr(cpp, "LoopNest", None)
    if nest is None or not hasattr(nest, "max_parallel_depth") or not hasattr(cpp, "ParallelDepth"):
        return False
    if getattr(nest.max_parallel_depth, "_grd_viz_serial", False):
        return True
    original = nest.max_parallel_depth

    def max_parallel_depth(self):
        d = original(self)
        loops = (self.loops or [])[d.start_depth:d.start_depth + d.parallel_depth]
        if any(loop.is_reduction for loop in loops):
            return cpp.ParallelDepth(parallel_depth=0, start_depth=d.start_depth)
        return d

    max_parallel_depth._grd_viz_serial = True  # type: ignore[attr-defined]
    nest.max_parallel_depth = max_parallel_depth
    return True


def _cache_key_pass():
    """A graph pass that changes nothing and names the patch above, the lowering of the matrix
    products (``gemm.lower_into_inductor``) and the thread count: its uuid is part of inductor's
    on-disk cache key, so a kernel compiled without the patch or the lowering (another program,
    another version) is never loaded for these updates, nor one compiled at another thread count
    (a kernel compiled at one thread, loaded by a process at two, sums some of its reductions
    wrongly: ``tests/test_grd_grads.py``)."""
    try:
        from torch._inductor.custom_graph_pass import CustomGraphPass
    except ImportError:  # pragma: no cover
        return None

    class SerialReductions(CustomGraphPass):
        def __call__(self, graph) -> None:
            return None

        def uuid(self) -> str:
            return (f"grd-viz serial reductions {serial}, products lowered to oneDNN {lowered}, "
                    f"{torch.get_num_threads()} threads")

    serial = _serial_reductions()
    lowered = gemm.lower_into_inductor()  # made by CompiledPart.compiled before this; cached
    return SerialReductions()


_KEY_PASS: list = []  # made at the first compile: importing inductor costs a second a command


class CompiledPart:
    def __init__(self, fn: Callable, what: str, dynamic: bool | None = False, whole: bool = False,
                 cpp_wrapper: bool = False):
        """``whole``: ``fn`` is a whole update that writes the optimizers' states itself; where
        its compile fails, the call returns None (the caller takes its eager form) rather than
        running ``fn`` eagerly. ``cpp_wrapper``: on the CPU, inductor writes the code that calls
        the program's kernels in C++ rather than Python (its ``cpp_wrapper`` option): the same
        kernels in the same order, called without Python between them, which pays where a
        program runs many small kernels (SAC's update at batch 256; ``bench/throughput.py``
        times the two side by side)."""
        self.fn, self.what, self.dynamic, self.whole = fn, what, dynamic, whole
        self.cpp_wrapper = cpp_wrapper
        self._compiled: dict[tuple[str, bool], Callable] = {}  # by (device type, C++ wrapper)

    def compiled(self, device: str = "cpu") -> Callable:
        """The compiled ``fn`` for tensors on ``device`` (a device type), with the C++ wrapper
        where ``cpp_wrapper`` holds and ``device`` is the CPU."""
        key = (device, self.cpp_wrapper and device == "cpu")
        if key not in self._compiled:
            # dynamic_threads: the C++ loops read the thread count at run time, not compile time
            # not fullgraph: under a dispatch mode (a FLOP counter, a profiler's) dynamo skips the
            # frame and the function runs eagerly instead of failing (tests check there is one graph)
            # no size or alignment asserts: the generated wrapper checks each input's and each
            # product's layout on every call (about a hundred calls of Python in SAC's update);
            # dynamo's guards already check the inputs, the products' layouts are fixed by their
            # operator, and the tests hold every compiled program to its eager form
            options: dict[str, Any] = {"cpp.dynamic_threads": True, "size_asserts": False,
                                       "alignment_asserts": False}
            gemm.lower_into_inductor()  # once a process, before the first compile
            if not _KEY_PASS:
                _KEY_PASS.append(_cache_key_pass())
            if _KEY_PASS[0] is not None:
                options["post_grad_custom_post_pass"] = _KEY_PASS[0]
            if key[1]:
                options["cpp_wrapper"] = True
            self._compiled[key] = torch.compile(self.fn, dynamic=self.dynamic, options=options)
        return self._compiled[key]

    def __call__(self, owner: Any, *args):
        """``fn(owner, *args)``, compiled while ``owner.compiled`` is true (the owner, a SAC or GRD
        module, is the function's first argument); None where a whole update's compile failed.
        Where the C++ wrapper fails, the program is compiled again with the Python wrapper, and
        only where that fails too does ``fn`` run eagerly: one line on stderr either way."""
        if getattr(owner, "compiled", False):
            device = next((a.device.type for a in args if isinstance(a, torch.Tensor)), "cpu")
            try:
                return self.compiled(device)(owner, *args)
            except Exception as e:  # noqa: BLE001 - inductor raises many kinds; eager below re-raises real bugs
                if self.cpp_wrapper and device == "cpu":
                    self.cpp_wrapper = False  # for this process: the same compile would fail again
                    out = self(owner, *args)  # where this fails too, it says so itself
                    if owner.compiled:
                        print(f"grd-viz: inductor's C++ wrapper for {self.what} failed ({_first_line(e)}); "
                              "calling its compiled kernels from Python", file=sys.stderr)
                    return out
                owner.compiled = False
                print(f"grd-viz: torch.compile of {self.what} failed ({_first_line(e)}); "
                      "running it eagerly (--no-compile skips the attempt)", file=sys.stderr)
                if self.whole:
                    return None
        return self.fn(owner, *args)


def _first_line(e: Exception) -> str:
    """``Kind: the first line of its message``, at most 160 characters of it."""
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0][:160] if text else ''}"
