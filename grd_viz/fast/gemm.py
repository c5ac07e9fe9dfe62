"""The hand-written updates' matrix products, through oneDNN on the CPU where it is faster.

torch's CPU build sends ``torch.mm`` to MKL's sgemm. On a CPU that MKL does not treat as its own
(an AMD EPYC, say) MKL takes a narrower code path than the CPU can run, while oneDNN, which
torch ships beside it, picks its kernels by instruction set. ``bench/gemm.py`` measures the two
side by side on the shapes the updates use.

:func:`mm` is ``a @ b``, :func:`addmm` the same with a bias; :func:`bmm` is ``torch.bmm`` for the
twin critics' stacked weights (two products). Each runs oneDNN's matrix product
(``torch.ops.mkldnn._linear_pointwise``) where :func:`onednn_pays` says so, else the plain torch
op. Inside ``torch.compile`` the product is one
opaque operator, ``grd_viz::mm`` (inductor lowers oneDNN's own op only for frozen weights), so a
compiled update calls the same kernels as its eager form. oneDNN's float32 product gives the same
bits at every thread count on these shapes (``tests/test_gemm.py``), as MKL's does under the
conditional reproducibility the package sets (``MKL_CBWR``): the resume guarantee holds.

Off the CPU, for other dtypes, and where autograd needs the graph, both are the plain torch ops.
"""

from __future__ import annotations

import torch

from grd_viz.model.networks import onednn_available

MIN_FLOP = 1_000_000
"""Below this many floating-point operations oneDNN's per-call setup costs more than its kernel saves."""

NARROW = 32
"""With the left factor transposed (a weight gradient's ``g^T x``) and fewer output columns than
this, oneDNN's product is slower than MKL's at two threads."""


def _layout(t: torch.Tensor) -> str | None:
    """'row' (row-major), 'col' (a transposed row-major matrix) or None (any other strides)."""
    rows, cols = t.shape
    if t.stride(1) == 1 and (t.stride(0) == cols or rows == 1):
        return "row"
    if t.stride(0) == 1 and (t.stride(1) == rows or cols == 1):
        return "col"
    return None


def onednn_pays(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Whether oneDNN's product is the faster for ``a @ b`` (both 2-D float32 on the CPU)."""
    m, k = a.shape
    n = b.shape[1]
    if min(m, n) < 2 or 2 * m * k * n < MIN_FLOP:
        return False
    la, lb = _layout(a), _layout(b)
    if la is None or lb is None:
        return False
    return not (la == "col" and n < NARROW)


def _mm_cpu(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    # x W^T with W = b^T, read in place whatever its strides; the choice of kernel is made by the
    # caller (mm, bmm), while tracing where compiled: this runs inside every compiled call
    return torch.ops.mkldnn._linear_pointwise(a, b.t(), None, "none", [], "")


_LIB: list = []  # the library object: the operator lives as long as it does


def _register() -> bool:
    """Define ``grd_viz::mm``; False where this torch cannot (then the plain products run)."""
    if hasattr(torch.ops.grd_viz, "mm"):  # a second import of this module (importlib.reload)
        return True
    # exact strides: inside a compiled program the operator sees the layouts it was traced with,
    # so the choice :func:`mm` made while tracing is the one the kernel makes
    tag = getattr(torch.Tag, "needs_exact_strides", None) or getattr(torch.Tag, "needs_fixed_stride_order", None)
    try:
        lib = torch.library.Library("grd_viz", "DEF")
        lib.define("mm(Tensor a, Tensor b) -> Tensor", tags=(tag,) if tag is not None else ())
        lib.impl("mm", _mm_cpu, "CPU")
        lib._register_fake("mm", lambda a, b: a.new_empty((a.shape[0], b.shape[1])))
        # torch's FLOP counter (FlopCounterMode) counts it as the product it is
        from torch.utils import flop_counter

        def flops(a_shape, b_shape, *args, out_shape=None, **kwargs) -> int:
            return 2 * a_shape[0] * a_shape[1] * b_shape[1]

        flop_counter.register_flop_formula(torch.ops.grd_viz.mm)(flops)
    except (AttributeError, RuntimeError, TypeError, ImportError):  # an older torch's library API
        return False
    _LIB.append(lib)
    return True


ONEDNN = onednn_available() and _register()
"""Whether :func:`mm` may take oneDNN's product; False gives ``torch.mm`` everywhere (the side-by-side
timing of ``bench/gemm.py`` and ``bench/throughput.py`` sets it)."""


def _plain(a: torch.Tensor, b: torch.Tensor) -> bool:
    return (not ONEDNN or a.device.type != "cpu" or a.dtype != torch.float32 or b.dtype != torch.float32
            or (torch.is_grad_enabled() and (a.requires_grad or b.requires_grad)))


def mm(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``torch.mm(a, b)``, through oneDNN where that is faster (:func:`onednn_pays`)."""
    if _plain(a, b) or not onednn_pays(a, b):
        return torch.mm(a, b)
    return torch.ops.grd_viz.mm(_rows(a), b)


def addmm(bias: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``torch.addmm(bias, a, b)``: where oneDNN's product is the faster, that product with the
    bias added after it; else the plain fused op."""
    if _plain(a, b) or not onednn_pays(a, b):
        return torch.addmm(bias, a, b)
    return torch.ops.grd_viz.mm(_rows(a), b).add_(bias)


def _rows(a: torch.Tensor) -> torch.Tensor:
    """The left factor row-major: oneDNN's product copies a transposed one first (a weight
    gradient's ``g^T``), and copied here, inside a compiled program, inductor writes that copy in
    a tiled loop, often the loop that computes ``a``, rather than aten's slower strided copy."""
    return a.contiguous() if _layout(a) == "col" and a.shape[0] > 1 else a


def bmm(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``torch.bmm(a, b)`` for a short batch (the twin critics' two): one :func:`mm` per member,
    stacked, where oneDNN's product is the faster for a member; else ``torch.bmm``."""
    if _plain(a, b) or not onednn_pays(a[0], b[0]):
        return torch.bmm(a, b)
    return torch.stack([torch.ops.grd_viz.mm(_rows(a[i]), b[i]) for i in range(a.shape[0])])
