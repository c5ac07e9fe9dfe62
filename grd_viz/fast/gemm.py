"""The hand-written updates' matrix products, through oneDNN on the CPU where it is faster.

torch's CPU build sends ``torch.mm`` to MKL's sgemm. On a CPU with AVX-512 that MKL does not
treat as its own (an AMD EPYC, say) MKL takes a narrower code path than the CPU can run, while
oneDNN, which torch ships beside it, picks its kernels by instruction set; on a CPU without
AVX-512 both run AVX2 and MKL's is the faster. So oneDNN's product serves where torch runs
AVX-512 (:data:`ONEDNN`). ``bench/gemm.py`` measures the two side by side on the shapes the
updates use.

:func:`mm` is ``a @ b``, :func:`addmm` the same with a bias (and, optionally, the ReLU after it);
:func:`bmm` is ``torch.bmm`` for the twin critics' stacked weights (two products), with the same
optional bias and ReLU. Each runs oneDNN's matrix product (``torch.ops.mkldnn._linear_pointwise``,
the bias and the ReLU applied by the kernel to each tile it writes) where :func:`onednn_pays` says
so, else the plain torch ops. oneDNN's bias and ReLU give the same bits as the separate ops.

Inside ``torch.compile`` the product is one opaque operator, ``grd_viz::mm`` (inductor lowers
oneDNN's own op only for frozen weights), so a compiled update calls the same kernels as its eager
form. Where this torch's inductor allows it (:func:`lower_into_inductor`), the compiled program
calls oneDNN's kernel directly rather than through the operator's Python. oneDNN's float32
product gives the same bits at every thread count on these shapes (``tests/test_gemm.py``), as
MKL's does under the conditional reproducibility the package sets (``MKL_CBWR``): the resume
guarantee holds.

Inside a compiled program on the CPU, a product against a small weight whose shape starves a GEMM
kernel (a short inner dimension, or a narrow output) is written as a loop instead
(:func:`loop_form`), which inductor fuses with the ops around it. Where MKL's kernel takes a
product of many rows and a narrow output, :func:`mm` computes its transpose, which MKL runs at up
to twice the rate (:data:`TALL`).

Off the CPU, for other dtypes, and where autograd needs the graph, both are the plain torch ops.
"""

from __future__ import annotations

import functools

import torch

from grd_viz.model.networks import onednn_available

MIN_FLOP = 1_000_000
"""Below this many floating-point operations oneDNN's per-call setup costs more than its kernel saves."""

NARROW = 32
"""With the left factor transposed (a weight gradient's ``g^T x``) and fewer output columns than
this, oneDNN's product is slower than MKL's at two threads."""

TALL = 1024
"""From this many rows, where MKL's kernel takes a product with fewer than :data:`NARROW` output
columns, :func:`mm` computes its transpose ``(b^T a^T)^T``, which MKL runs at up to twice the rate
(``bench/gemm.py``: phi_rew's 4000-row gradient to its masked inputs). The SAC update's products,
of 256-512 rows, stay as they are."""

LOOPS = True
"""Whether a compiled program writes a product with a short inner dimension or a narrow output
as a loop of its own (:func:`as_loop`) rather than calling a GEMM (``bench/throughput.py`` times
the two side by side)."""

SHORT = 32
"""A product ``a @ b`` with at most this many inner terms and a right factor of at most
:data:`SMALL` row-major elements is written as that many outer products, summed in order."""

FEW = 16
"""A product with at most this many output columns and a small right factor stored transposed
(a layer's weight) is written as one dot product per output element."""

SMALL = 8192
"""The right factor's size (elements) up to which a loop keeps it in the first-level cache."""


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


def _mm_cpu(a: torch.Tensor, b: torch.Tensor, bias: torch.Tensor | None = None, act: str = "none") -> torch.Tensor:
    # x W^T (+ bias, then act) with W = b^T, read in place whatever its strides; the choice of
    # kernel is made by the caller (mm, addmm, bmm), while tracing where compiled
    return torch.ops.mkldnn._linear_pointwise(a, b.t(), bias, act, [], "")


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
        # act: "none" or "relu" (oneDNN's post-op names)
        lib.define("mm(Tensor a, Tensor b, Tensor? bias=None, str act='none') -> Tensor",
                   tags=(tag,) if tag is not None else ())
        lib.impl("mm", _mm_cpu, "CPU")
        lib._register_fake("mm", lambda a, b, bias=None, act="none": a.new_empty((a.shape[0], b.shape[1])))
        # torch's FLOP counter (FlopCounterMode) counts it as the product it is
        from torch.utils import flop_counter

        def flops(a_shape, b_shape, *args, out_shape=None, **kwargs) -> int:
            return 2 * a_shape[0] * a_shape[1] * b_shape[1]

        flop_counter.register_flop_formula(torch.ops.grd_viz.mm)(flops)
    except (AttributeError, RuntimeError, TypeError, ImportError):  # an older torch's library API
        return False
    _LIB.append(lib)
    return True


def wide_vectors() -> bool:
    """Whether torch's CPU kernels run AVX-512 on this machine (``torch.backends.cpu``): where they
    do, oneDNN's product runs its AVX-512 kernels, which MKL does not run on a CPU it does not treat
    as Intel's; where they do not, both run AVX2 and MKL's product is the faster on the updates'
    shapes (``bench/gemm.py``)."""
    try:
        return torch.backends.cpu.get_cpu_capability().startswith("AVX512")
    except (AttributeError, RuntimeError):  # pragma: no cover - another torch
        return False


AVAILABLE = onednn_available() and _register()
"""Whether this torch can run oneDNN's product as :func:`mm`'s (the operator ``grd_viz::mm``)."""

ONEDNN = AVAILABLE and wide_vectors()
"""Whether :func:`mm` may take oneDNN's product: where it can and the CPU runs AVX-512
(:func:`wide_vectors`). False gives ``torch.mm`` everywhere; the side-by-side timing of
``bench/gemm.py`` and ``bench/throughput.py`` sets it either way."""


@functools.cache
def lower_into_inductor() -> bool:
    """Have inductor compile ``grd_viz::mm`` to a direct call of oneDNN's kernel, with the right
    factor's transpose as a view: the compiled program then runs no Python per product (the
    operator's own takes some microseconds a call). The operator keeps its exact-strides tag, so
    the kernel sees the layouts :func:`mm` chose it for. False where this torch's inductor has no
    such hooks (then the operator's Python runs, with the same kernels and bits). Called before
    the first compile (``grd_viz.fast.compiling``); it names itself in inductor's cache key there."""
    try:
        from torch._inductor import ir
        from torch._inductor.lowering import lowerings, permute, register_lowering

        op = torch.ops.grd_viz.mm.default  # AttributeError where _register could not define it
        if op not in lowerings:
            def lowered(a, b, bias=None, act="none"):
                call = ir.FallbackKernel.create(torch.ops.mkldnn._linear_pointwise.default,
                                                a, permute(b, [1, 0]), bias, act, [], "")
                return ir.TensorBox.create(call)

            register_lowering(op, type_promotion_kind=None)(lowered)
        return True
    except (ImportError, AttributeError, TypeError):  # another torch's inductor
        return False


def _needs_graph(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Whether autograd records ``a @ b`` (then only torch's own differentiable ops serve)."""
    return torch.is_grad_enabled() and (a.requires_grad or b.requires_grad)


def _plain(a: torch.Tensor, b: torch.Tensor) -> bool:
    return (not ONEDNN or a.device.type != "cpu" or a.dtype != torch.float32 or b.dtype != torch.float32
            or _needs_graph(a, b))


def _tall_and_narrow(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Whether MKL's product ``a @ b`` is the faster as its transpose (:data:`TALL`)."""
    return (a.shape[0] >= TALL and b.shape[1] < NARROW and a.device.type == "cpu" and a.dtype == torch.float32
            and not _needs_graph(a, b))


def _act(relu: bool) -> str:
    return "relu" if relu else "none"  # oneDNN's post-op names


def fused(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Whether :func:`mm` (and :func:`addmm`) take oneDNN's product for ``a @ b``."""
    return not _plain(a, b) and onednn_pays(a, b)


def loop_form(a: torch.Tensor, b: torch.Tensor) -> str | None:
    """The loop a compiled program writes for ``a @ b`` in place of a GEMM call (:func:`as_loop`),
    or None. On the CPU, for a small right factor (:data:`SMALL`), which the loop keeps in the
    first-level cache:

    - 'outer' for a short inner dimension (:data:`SHORT`) and a row-major right factor: the sum
      of the outer products, term by term;
    - 'dots' for a narrow output (:data:`FEW` columns) and a transposed row-major right factor
      (a layer's ``x W^T``): each output element one dot product down a row.

    At such shapes a GEMM kernel runs far below its rate: a 4352 x 9 by 9 x 256 product (phi_dyn's
    gradient back through its last layer) ran at about an eighth of the kernel's rate on products
    of 256 inner terms. Each output element is summed in a fixed order whatever the thread count
    (the loops split their rows among the threads, never a sum)."""
    if not LOOPS or a.device.type != "cpu" or b.numel() > SMALL or _needs_graph(a, b):
        return None
    if a.shape[1] <= SHORT and _layout(b) == "row":
        return "outer"
    if b.shape[1] <= FEW and _layout(b) == "col" and b.shape[1] > 1:
        return "dots"
    return None


def as_loop(a: torch.Tensor, b: torch.Tensor) -> str | None:
    """:func:`loop_form` inside a compiled program, where inductor fuses the loop with the ops
    around it (a ReLU's backward, a bias); None eagerly, where each term would be an op of its own."""
    return loop_form(a, b) if torch.compiler.is_compiling() else None


def _loop(form: str, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a @ b`` as the loop :func:`loop_form` named."""
    if form == "dots":
        return (a[:, None, :] * b.t()[None]).sum(-1)
    out = a[:, :1] * b[0]
    for k in range(1, a.shape[1]):
        out = out + a[:, k:k + 1] * b[k]
    return out


def mm(a: torch.Tensor, b: torch.Tensor, relu: bool = False) -> torch.Tensor:
    """``torch.mm(a, b)``, and with ``relu`` its ReLU, through oneDNN where that is faster
    (:func:`onednn_pays`; the ReLU then taken by the kernel as it writes the output), or as a
    loop in a compiled program where that is (:func:`as_loop`); with MKL's kernel, a tall product
    with a narrow output as its transpose (:data:`TALL`)."""
    form = as_loop(a, b)
    if form:
        out = _loop(form, a, b)
        return torch.relu(out) if relu else out
    if not fused(a, b):
        out = torch.mm(b.t(), a.t()).t() if _tall_and_narrow(a, b) else torch.mm(a, b)
        return torch.relu(out) if relu else out
    return torch.ops.grd_viz.mm(_rows(a), b, None, _act(relu))


def addmm(bias: torch.Tensor, a: torch.Tensor, b: torch.Tensor, relu: bool = False) -> torch.Tensor:
    """``torch.addmm(bias, a, b)`` (1-D ``bias``), and with ``relu`` its ReLU: where oneDNN's
    product is the faster, one call of it that adds the bias (and takes the ReLU) as it writes
    the output; else the plain ops (or a loop, as :func:`mm`)."""
    form = as_loop(a, b)
    if form:
        out = _loop(form, a, b) + bias
        return torch.relu(out) if relu else out
    if not fused(a, b):
        out = torch.addmm(bias, a, b)
        return torch.relu_(out) if relu else out
    return torch.ops.grd_viz.mm(_rows(a), b, bias, _act(relu))


def _rows(a: torch.Tensor) -> torch.Tensor:
    """The left factor row-major: oneDNN's product copies a transposed one first (a weight
    gradient's ``g^T``), and copied here, inside a compiled program, inductor writes that copy in
    a tiled loop, often the loop that computes ``a``, rather than aten's slower strided copy."""
    return a.contiguous() if _layout(a) == "col" and a.shape[0] > 1 else a


def bmm(a: torch.Tensor, b: torch.Tensor, bias: torch.Tensor | None = None, relu: bool = False) -> torch.Tensor:
    """``torch.bmm(a, b)`` for a short batch (the twin critics' two), then, if given, the bias
    (E, 1, n) added in place, then with ``relu`` the ReLU in place: one oneDNN product per member
    (bias and ReLU inside it), stacked, where that is the faster for a member; else the plain ops."""
    if not fused(a[0], b[0]):
        out = torch.bmm(a, b)
        if bias is not None:
            out = out.add_(bias)
        return torch.relu_(out) if relu else out
    return torch.stack([torch.ops.grd_viz.mm(_rows(a[i]), b[i], None if bias is None else bias[i].reshape(-1),
                                             _act(relu)) for i in range(a.shape[0])])
