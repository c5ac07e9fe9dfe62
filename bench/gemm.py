"""MKL's and oneDNN's float32 matrix products side by side, on the shapes the updates use.

    python bench/gemm.py [--threads 1,2]

For each product of the SAC update and of GRD's model step on HalfCheetah-v5 (M x K x N, with the
left factor row-major or transposed, as the forward, input-gradient and weight-gradient products
have them; ``col/col``: both factors transposed), at each thread count: ``torch.mm`` (MKL's sgemm
in torch's CPU build), the oneDNN kernel (``torch.ops.mkldnn._linear_pointwise``), their ratio, and
which of the two ``grd_viz.fast.gemm.mm`` takes on this CPU (``gemm.ONEDNN``, ``onednn_pays``).
Then the 1024^3 rate of each. Times are the best of five repeats of about 50 ms each, the two
kernels alternating. Writes ``bench/out/gemm-<torch's CPU capability>.txt`` (``gemm-avx512.txt``,
``gemm-avx2.txt``): one table per kind of CPU.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from grd_viz.fast import gemm

CAPABILITY = torch.backends.cpu.get_cpu_capability()
OUT = Path(__file__).resolve().parent / "out" / f"gemm-{CAPABILITY.lower().replace(' ', '-')}.txt"

# (M, K, N, left factor's layout, what): HalfCheetah, 17 state dims, 6 actions, batch 256, the
# actor's 512-row pass; GRD: 4 x 1000 trajectory steps, 256 transitions x 17 targets, K = 3 components
SHAPES = [
    (512, 17, 256, "row", "SAC actor, first layer"),
    (512, 256, 256, "row", "SAC actor, second layer"),
    (512, 256, 12, "row", "SAC actor, output layer"),
    (256, 23, 256, "row", "SAC critic, first layer"),
    (256, 256, 256, "row", "SAC critic second layer; input gradients"),
    (256, 256, 256, "col", "SAC weight gradient, 256 x 256"),
    (23, 256, 256, "col", "SAC critic first-layer weight gradient"),
    (12, 256, 256, "col", "SAC actor output-layer weight gradient"),
    (4000, 24, 256, "row", "phi_rew first layer"),
    (4000, 256, 256, "row", "phi_rew second layer; input gradient"),
    (4000, 256, 23, "row", "phi_rew input gradient to the masked inputs, g1 w1 (not the form taken)"),
    (23, 256, 4000, "col/col", "phi_rew input gradient to the masked inputs, as w1^T g1^T"),
    (256, 4000, 256, "col", "phi_rew second-layer weight gradient"),
    (24, 4000, 256, "col", "phi_rew first-layer weight gradient"),
    (256, 24, 4352, "row", "phi_dyn folded first layer"),
    (4352, 256, 256, "row", "phi_dyn second layer; input gradient"),
    (4352, 256, 9, "row", "phi_dyn output layer"),
    (256, 4352, 256, "col", "phi_dyn second-layer weight gradient"),
    (9, 4352, 256, "col", "phi_dyn output-layer weight gradient"),
    (24, 256, 4352, "col", "phi_dyn first-layer weight gradient"),
]


def best_time(fn, repeats: int = 5, budget: float = 0.05) -> float:
    fn()
    n, t = 0, time.perf_counter()
    while time.perf_counter() - t < budget:
        fn()
        n += 1
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n)
    return best


def onednn(a, b):
    return torch.ops.mkldnn._linear_pointwise(a, b.t(), None, "none", [], "")


def times(a: torch.Tensor, b: torch.Tensor) -> tuple[float, float]:
    """(MKL's, oneDNN's) best time for a @ b, each measured twice, alternating."""
    t_mkl, t_dnn = [], []
    for _ in range(2):
        t_mkl.append(best_time(lambda: torch.mm(a, b)))
        t_dnn.append(best_time(lambda: onednn(a, b)))
    return min(t_mkl), min(t_dnn)


def thread_counts(text: str) -> list[int]:
    try:
        counts = [int(t) for t in text.split(",")]
    except ValueError:
        counts = []
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give thread counts as positive integers, e.g. 1,2")
    return counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", default="1,2", type=thread_counts, help="comma-separated thread counts")
    args = ap.parse_args()
    if not gemm.AVAILABLE:
        raise SystemExit("this torch build has no oneDNN: nothing to compare")
    lines = [f"torch {torch.__version__}, CPU capability {CAPABILITY}; times in microseconds, MKL / oneDNN; the kernel "
             f"grd_viz.fast.gemm takes here (oneDNN's where it pays: {'on' if gemm.ONEDNN else 'off'} on this CPU)"]
    gen = torch.Generator().manual_seed(0)
    for threads in args.threads:
        torch.set_num_threads(threads)
        lines.append(f"--- {threads} thread(s)")
        for m, k, n, layout, what in SHAPES:
            left, _, right = layout.partition("/")
            a = torch.randn(m, k, generator=gen) if left == "row" else torch.randn(k, m, generator=gen).t()
            b = torch.randn(k, n, generator=gen) if right in ("", "row") else torch.randn(n, k, generator=gen).t()
            t_mkl, t_dnn = times(a, b)
            pick = "oneDNN" if gemm.ONEDNN and gemm.onednn_pays(a, b) else "MKL"
            lines.append(f"{m:5d} x {k:4d} x {n:4d} {layout:7s} {t_mkl * 1e6:9.1f} / {t_dnn * 1e6:9.1f} "
                         f"({t_mkl / t_dnn:4.2f}x)  takes {pick:6s}  {what}")
        a, b = torch.randn(1024, 1024, generator=gen), torch.randn(1024, 1024, generator=gen)
        rates = [2 * 1024 ** 3 / t / 1e9 for t in times(a, b)]
        lines.append(f"1024^3: MKL {rates[0]:.0f} GFLOP/s, oneDNN {rates[1]:.0f} GFLOP/s ({rates[1] / rates[0]:.2f}x)")
        print("\n".join(lines[-len(SHAPES) - 2:]), flush=True)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
