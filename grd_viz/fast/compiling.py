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
from typing import Any, Callable

import torch

HAND_GRADS = True
"""The one switch of the speed layer: whether ``SAC.update`` and a compiled ``GRD.update`` use the
hand-written gradients (else both take their autograd reference)."""

# inductor's own lowering calls a torch helper it has deprecated: not the user's to act on
warnings.filterwarnings("ignore", message=r"`torch\._prims_common\.check` is deprecated", category=FutureWarning)


class CompiledPart:
    def __init__(self, fn: Callable, what: str, dynamic: bool | None = False):
        self.fn, self.what, self.dynamic = fn, what, dynamic
        self._compiled: Callable | None = None

    def compiled(self) -> Callable:
        if self._compiled is None:
            # dynamic_threads: the C++ loops read the thread count at run time, not compile time
            # not fullgraph: under a dispatch mode (a FLOP counter, a profiler's) dynamo skips the
            # frame and the function runs eagerly instead of failing (tests check there is one graph)
            self._compiled = torch.compile(self.fn, dynamic=self.dynamic, options={"cpp.dynamic_threads": True})
        return self._compiled

    def __call__(self, owner: Any, *args):
        """``fn(owner, *args)``, compiled while ``owner.compiled`` is true (the owner, a SAC or GRD
        module, is the function's first argument)."""
        if getattr(owner, "compiled", False):
            try:
                return self.compiled()(owner, *args)
            except Exception as e:  # noqa: BLE001 - inductor raises many kinds; eager below re-raises real bugs
                owner.compiled = False
                text = str(e).strip()
                first = text.splitlines()[0][:160] if text else ""
                print(f"grd-viz: torch.compile of {self.what} failed ({type(e).__name__}: {first}); "
                      "running it eagerly (--no-compile skips the attempt)", file=sys.stderr)
        return self.fn(owner, *args)
