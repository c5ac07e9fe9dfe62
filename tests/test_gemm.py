"""grd_viz.fast.gemm: the updates' matrix products through oneDNN, the same bits at every thread count."""

import pytest
import torch

from grd_viz.fast import gemm

needs_onednn = pytest.mark.skipif(not gemm.AVAILABLE, reason="no oneDNN in this torch build")


@pytest.fixture
def onednn(monkeypatch):
    """oneDNN's product taken where it pays, whatever this CPU's default (``gemm.ONEDNN``)."""
    monkeypatch.setattr(gemm, "ONEDNN", True)

# (M, K, N) of the products in the SAC update (HalfCheetah: 17 state dims, 6 actions, batch 256,
# the actor's 512-row pass) and in GRD's model step (4000 trajectory steps, 256 x 17 transitions)
SHAPES = [(512, 17, 256), (512, 256, 256), (512, 256, 12), (256, 23, 256), (256, 256, 256), (12, 256, 256),
          (23, 256, 256), (256, 4000, 256), (26, 4000, 256), (4352, 256, 256), (4352, 256, 9), (9, 4352, 256),
          (256, 24, 4352), (24, 256, 4352), (4000, 256, 23)]


def _factor(rows: int, cols: int, layout: str, gen: torch.Generator) -> torch.Tensor:
    if layout == "row":
        return torch.randn(rows, cols, generator=gen)
    return torch.randn(cols, rows, generator=gen).t()  # a transposed view: column-major


def _pairs():
    gen = torch.Generator().manual_seed(0)
    for m, k, n in SHAPES:
        for la, lb in (("row", "row"), ("row", "col"), ("col", "row")):
            yield (m, k, n, la, lb), _factor(m, k, la, gen), _factor(k, n, lb, gen)


def test_mm_is_torch_mm_to_float32_rounding_on_every_layout():
    for what, a, b in _pairs():
        ref = torch.mm(a.double(), b.double())
        # float32 rounding of a k-term sum: a few ulps of sum |a_i b_i|
        tol = 8 * torch.finfo(torch.float32).eps * torch.mm(a.abs().double(), b.abs().double())
        err = (gemm.mm(a, b).double() - ref).abs()
        assert bool((err <= tol).all()), what
        assert gemm.mm(a, b).shape == (a.shape[0], b.shape[1])


@pytest.mark.parametrize("onednn", [True, False], ids=["oneDNN", "MKL"])
def test_each_kernel_gives_the_same_bits_at_every_thread_count(onednn, monkeypatch):
    """oneDNN's product as it is, and MKL's (where it serves: a CPU without AVX-512) under the
    package's ``MKL_CBWR``, give the same bits at 1 to 4 threads on every shape the updates use."""
    if onednn and not gemm.AVAILABLE:
        pytest.skip("no oneDNN in this torch build")
    monkeypatch.setattr(gemm, "ONEDNN", onednn)
    threads = torch.get_num_threads()
    taken = 0
    try:
        for what, a, b in _pairs():
            taken += gemm.fused(a, b)
            outs = []
            for t in (1, 2, 3, 4):
                torch.set_num_threads(t)
                outs.append(gemm.mm(a, b))
            assert all(torch.equal(o, outs[0]) for o in outs[1:]), what
    finally:
        torch.set_num_threads(threads)
    assert taken >= len(SHAPES) if onednn else taken == 0  # most products here take oneDNN's kernel where it serves


def test_a_tall_narrow_product_through_mkl_is_its_transpose(monkeypatch):
    """Where MKL's kernel serves, a product of ``gemm.TALL`` rows or more and fewer than
    ``gemm.NARROW`` output columns (phi_rew's gradient to its 23 masked inputs) is computed as its
    transpose, which MKL runs at up to twice the rate; a shorter or wider one, and one under
    autograd, as it is; compiled, the same product."""
    from types import SimpleNamespace

    from torch.profiler import ProfilerActivity, profile

    from grd_viz.fast.compiling import CompiledPart

    monkeypatch.setattr(gemm, "ONEDNN", False)
    gen = torch.Generator().manual_seed(3)
    cases = ((gemm.TALL, gemm.NARROW - 1, True), (gemm.TALL - 1, 23, False), (4000, gemm.NARROW, False))
    for m, n, transposed in cases:
        a, b = torch.randn(m, 256, generator=gen), torch.randn(256, n, generator=gen)
        with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
            out = gemm.mm(a, b)
        shapes = [e.input_shapes[:2] for e in prof.events() if e.name == "aten::mm"]
        assert shapes == [[[n, 256], [256, m]] if transposed else [[m, 256], [256, n]]], (m, n, shapes)
        tol = 8 * torch.finfo(torch.float32).eps * torch.mm(a.abs().double(), b.abs().double())
        assert bool(((out.double() - torch.mm(a.double(), b.double())).abs() <= tol).all()), (m, n)
        assert torch.equal(gemm.mm(a, b, relu=True), torch.relu(out)), (m, n)
    a = torch.randn(4000, 256, generator=gen, requires_grad=True)
    assert not gemm._tall_and_narrow(a, torch.randn(256, 23))
    owner, part = SimpleNamespace(compiled=True), CompiledPart(lambda owner, a, b: gemm.mm(a, b), "a test's product")
    a, b = torch.randn(gemm.TALL, 256, generator=gen), torch.randn(256, 23, generator=gen)
    with torch.no_grad():
        assert torch.equal(part(owner, a, b), gemm.mm(a, b)) and owner.compiled


def test_the_default_kernel_is_onednns_where_torch_runs_avx512(monkeypatch):
    """oneDNN's product is the default where torch's CPU kernels run AVX-512 (where MKL, on a CPU
    it does not treat as Intel's, does not), MKL's elsewhere."""
    assert gemm.ONEDNN == (gemm.AVAILABLE and gemm.wide_vectors())
    assert gemm.wide_vectors() == torch.backends.cpu.get_cpu_capability().startswith("AVX512")
    for capability, wide in (("AVX512", True), ("AVX512_BF16", True), ("AVX2", False), ("DEFAULT", False)):
        monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda c=capability: c)
        assert gemm.wide_vectors() is wide, capability


@needs_onednn
@pytest.mark.usefixtures("onednn")
def test_the_choice_of_kernel():
    a, b = torch.randn(256, 256), torch.randn(256, 256)
    assert gemm.onednn_pays(a, b) and gemm.onednn_pays(a.t(), b) and gemm.onednn_pays(a, b.t())
    assert not gemm.onednn_pays(a, b[:, :1])                       # a matrix-vector product
    assert not gemm.onednn_pays(torch.randn(8, 8), torch.randn(8, 8))   # too small to pay for the setup
    assert not gemm.onednn_pays(a.t(), b[:, :16].contiguous())     # transposed left factor, narrow output
    assert not gemm.onednn_pays(a[:, ::2], b[::2])                 # strides neither row- nor column-major
    # the right factor a slice of a wider row-major matrix (the twin critics' action columns) is
    # not dense either way: the plain product
    assert not gemm.onednn_pays(a, torch.randn(256, 512)[:, :256])
    assert torch.equal(gemm.mm(a, b), torch.ops.mkldnn._linear_pointwise(a, b.t(), None, "none", [], ""))
    assert torch.equal(gemm.mm(a, b[:, :1]), torch.mm(a, b[:, :1]))


def test_plain_where_oneDNN_cannot_serve():
    a = torch.randn(64, 300, requires_grad=True)
    b = torch.randn(300, 64)
    y = gemm.mm(a, b)                      # autograd needs the graph: torch.mm, differentiable
    y.sum().backward()
    assert torch.allclose(a.grad, b.sum(1).expand(64, -1), rtol=1e-4, atol=1e-4)
    a64, b64 = torch.randn(64, 300, dtype=torch.float64), torch.randn(300, 64, dtype=torch.float64)
    assert torch.equal(gemm.mm(a64, b64), torch.mm(a64, b64))
    old = gemm.ONEDNN
    try:
        gemm.ONEDNN = False
        assert torch.equal(gemm.mm(a.detach(), b), torch.mm(a.detach(), b))
    finally:
        gemm.ONEDNN = old


@pytest.mark.parametrize("onednn", [True, False])
def test_addmm_is_the_product_and_its_bias(onednn, monkeypatch):
    """With either kernel: oneDNN's adds the bias as it writes the product, which gives the bits of
    the product and then the bias; MKL's is ``torch.addmm``."""
    if onednn and not gemm.AVAILABLE:
        pytest.skip("no oneDNN in this torch build")
    monkeypatch.setattr(gemm, "ONEDNN", onednn)
    gen = torch.Generator().manual_seed(3)
    bias, a = torch.randn(256, generator=gen), torch.randn(512, 300, generator=gen)
    b = torch.randn(256, 300, generator=gen)
    assert torch.allclose(gemm.addmm(bias, a, b.t()), torch.addmm(bias, a, b.t()), rtol=1e-5, atol=1e-4)
    if onednn:
        assert torch.equal(gemm.addmm(bias, a, b.t()), gemm.mm(a, b.t()) + bias)
    else:
        assert torch.equal(gemm.addmm(bias, a, b.t()), torch.addmm(bias, a, b.t()))
    small = torch.randn(4, 300, generator=gen)  # too small for oneDNN: the plain fused op, to the bit
    assert torch.equal(gemm.addmm(bias[:4], small, small.t()), torch.addmm(bias[:4], small, small.t()))


@needs_onednn
@pytest.mark.usefixtures("onednn")
def test_the_kernels_bias_and_relu_give_the_bits_of_the_separate_ops():
    # oneDNN's post-ops, at every thread count: relu(a b + bias) as one call is the product, then
    # the bias, then the ReLU, to the bit, for the layers of the updates (and the twin critics')
    gen = torch.Generator().manual_seed(4)
    old = torch.get_num_threads()
    try:
        for threads in (1, 2, 3):
            torch.set_num_threads(threads)
            for m, k, n in ((512, 17, 256), (512, 256, 256), (256, 23, 256), (4000, 25, 256), (4352, 256, 9)):
                a, w, bias = (torch.randn(m, k, generator=gen), torch.randn(n, k, generator=gen),
                              torch.randn(n, generator=gen))
                assert gemm.fused(a, w.t())
                assert torch.equal(gemm.addmm(bias, a, w.t()), gemm.mm(a, w.t()) + bias)
                assert torch.equal(gemm.addmm(bias, a, w.t(), relu=True), torch.relu(gemm.mm(a, w.t()) + bias))
                assert torch.equal(gemm.mm(a, w.t(), relu=True), torch.relu(gemm.mm(a, w.t())))
            x = torch.randn(256, 23, generator=gen).expand(2, -1, -1)
            w2, b2 = torch.randn(2, 23, 256, generator=gen), torch.randn(2, 1, 256, generator=gen)
            assert torch.equal(gemm.bmm(x, w2, b2, relu=True), torch.relu(gemm.bmm(x, w2) + b2))
    finally:
        torch.set_num_threads(old)


def test_plain_bias_and_relu_are_torchs_ops():
    gen = torch.Generator().manual_seed(5)
    a, w, bias = torch.randn(4, 30, generator=gen), torch.randn(8, 30, generator=gen), torch.randn(8, generator=gen)
    assert not gemm.fused(a, w.t())  # under 1 MFLOP
    assert torch.equal(gemm.addmm(bias, a, w.t(), relu=True), torch.relu(torch.addmm(bias, a, w.t())))
    assert torch.equal(gemm.mm(a, w.t(), relu=True), torch.relu(torch.mm(a, w.t())))
    x, w2, b2 = torch.randn(2, 4, 30, generator=gen), torch.randn(2, 30, 1, generator=gen), torch.randn(2, 1, 1)
    assert torch.equal(gemm.bmm(x, w2, b2, relu=True), torch.relu(torch.bmm(x, w2) + b2))


def test_torch_flop_counter_counts_the_product():
    from torch.utils.flop_counter import FlopCounterMode

    a, b = torch.randn(300, 200), torch.randn(200, 100)
    with FlopCounterMode(display=False) as fc:
        gemm.mm(a, b), gemm.mm(a.t().contiguous().t(), b), gemm.bmm(torch.randn(2, 300, 200), torch.randn(2, 200, 100))
    assert fc.get_total_flops() == 4 * 2 * 300 * 200 * 100


def test_bmm_is_torch_bmm_for_the_twin_critics():
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(256, 23, generator=gen).expand(2, -1, -1)
    w = torch.randn(2, 23, 256, generator=gen)
    h = torch.randn(2, 256, 256, generator=gen)
    for a, b in ((x, w), (h, torch.randn(2, 256, 256, generator=gen).transpose(1, 2)),
                 (h.transpose(1, 2), torch.randn(2, 256, 256, generator=gen)), (h, torch.randn(2, 256, 1))):
        ref = torch.bmm(a.double(), b.double())
        assert torch.allclose(gemm.bmm(a, b).double(), ref, rtol=1e-4, atol=1e-3)


@needs_onednn
@pytest.mark.usefixtures("onednn")
def test_a_compiled_program_calls_the_same_kernel():
    from torch.profiler import ProfilerActivity, profile

    def f(x, w, b, g):
        h = gemm.addmm(b, x, w.t(), relu=True)
        h2 = gemm.mm(x, w.t(), relu=True)
        return h2, gemm.mm(torch.where(h > 0, g, 0).t(), x), gemm.mm(g, w)

    lowered = gemm.lower_into_inductor()  # as grd_viz.fast.compiling does before its first compile
    gen = torch.Generator().manual_seed(2)
    x, w, b = torch.randn(600, 64, generator=gen), torch.randn(64, 64, generator=gen), torch.randn(64, generator=gen)
    g = torch.randn(600, 64, generator=gen)
    compiled = torch.compile(f, fullgraph=True)
    for e, c in zip(f(x, w, b, g), compiled(x, w, b, g)):
        assert torch.equal(e, c)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        compiled(x, w, b, g)
    names = {e.key for e in prof.key_averages()}
    assert "mkldnn::_linear_pointwise" in names
    # lowered, the program calls oneDNN's kernel itself, not the operator's Python
    assert ("grd_viz::mm" in names) != lowered


# the small products a compiled program writes as loops (gemm.as_loop), as the updates have them:
# (M, K, N, the right factor's layout, the loop); the right factor is a weight, the left an activation
LOOPED = [(4352, 9, 256, "row", "outer"),   # GRD's dynamics: the mixture's gradient back through its last layer
          (256, 23, 256, "row", "outer"),   # a twin critic's first layer on (s, a)
          (256, 12, 256, "row", "outer"),   # the actor's output gradient back through its last layer
          (512, 256, 12, "col", "dots"),    # the actor's last layer
          (256, 256, 6, "col", "dots"),     # a critic's gradient on the action columns
          (4352, 256, 9, "col", "dots")]    # GRD's dynamics' last layer


def test_the_small_products_that_a_compiled_program_writes_as_loops():
    gen = torch.Generator().manual_seed(6)
    for m, k, n, layout, form in LOOPED:
        assert gemm.loop_form(_factor(m, k, "row", gen), _factor(k, n, layout, gen)) == form, (m, k, n)
    a, row = torch.randn(256, 23, generator=gen), torch.randn(23, 256, generator=gen)
    assert gemm.as_loop(a, row) is None                   # eagerly: always the GEMM
    if gemm.ONEDNN:
        assert torch.equal(gemm.mm(a, row), torch.ops.mkldnn._linear_pointwise(a, row.t(), None, "none", [], ""))
    assert gemm.loop_form(a, row.t().contiguous().t()) is None           # a short inner dimension, transposed
    assert gemm.loop_form(torch.randn(256, 24), torch.randn(24, 4352)) is None   # a right factor too large to keep
    assert gemm.loop_form(torch.randn(4000, 256), torch.randn(23, 256).t()) is None  # too many output columns
    assert gemm.loop_form(torch.randn(256, 256), torch.randn(1, 256).t()) is None  # a matrix-vector product
    old = gemm.LOOPS
    try:
        gemm.LOOPS = False
        assert gemm.loop_form(a, row) is None
    finally:
        gemm.LOOPS = old
    with torch.enable_grad():
        assert gemm.loop_form(a.requires_grad_(), row) is None


def test_a_compiled_loop_is_the_product_with_the_same_bits_at_every_thread_count():
    from types import SimpleNamespace

    from torch.profiler import ProfilerActivity, profile

    from grd_viz.fast.compiling import CompiledPart

    def f(owner, a, b, bias):
        return gemm.mm(a, b), gemm.addmm(bias, a, b, relu=True)

    gen = torch.Generator().manual_seed(7)
    owner, threads = SimpleNamespace(compiled=True), torch.get_num_threads()
    try:
        # dynamo compiles a program per thread count: one for each shape and count
        with torch._dynamo.config.patch(recompile_limit=4 * len(LOOPED)):
            for m, k, n, layout, _ in LOOPED:
                a, b, bias = _factor(m, k, "row", gen), _factor(k, n, layout, gen), torch.randn(n, generator=gen)
                part = CompiledPart(f, "a test's products")   # the updates' compile options
                with torch.no_grad():
                    outs = []
                    for t in (1, 2, 3):
                        torch.set_num_threads(t)
                        outs.append(part(owner, a, b, bias))
                    with profile(activities=[ProfilerActivity.CPU]) as prof:
                        part(owner, a, b, bias)
                assert owner.compiled                         # compiled, not run eagerly after a failure
                names = {e.key for e in prof.key_averages()}
                assert not names & {"mkldnn::_linear_pointwise", "aten::mm", "aten::addmm", "grd_viz::mm"}, (m, k, n)
                ref = torch.mm(a.double(), b.double())
                tol = 8 * torch.finfo(torch.float32).eps * torch.mm(a.abs().double(), b.abs().double())
                product, layer = outs[0]
                assert bool(((product.double() - ref).abs() <= tol).all()), (m, k, n)
                assert bool(((layer.double() - torch.relu(ref + bias.double())).abs() <= tol + 1e-6).all()), (m, k, n)
                for other in outs[1:]:
                    assert all(torch.equal(x, y) for x, y in zip(outs[0], other)), (m, k, n)
    finally:
        torch.set_num_threads(threads)
