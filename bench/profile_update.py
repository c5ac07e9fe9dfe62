"""Where the time of an update above its FLOP floor goes, from profiler traces.

    python bench/profile_update.py [--env HalfCheetah-v5] [--updates 30] [--threads 1,2] [--only-outside]

For GRD's full update and SAC's update (``--method sac-dense``, batch 256) on HalfCheetah-v5, at
each thread count and in each compiled form (``parts``: the compiled parts with ``adam_step``
between them; ``whole``: the update as one compiled program called steady, the default; see
``grd_viz.fast.compiling.WHOLE`` and ``STEADY``; ``whole`` with each call through dynamo's entry;
``whole`` with the other kernel's matrix products (MKL's in place of oneDNN's where the CPU runs
AVX-512, else oneDNN's in place of MKL's: ``grd_viz.fast.gemm.ONEDNN`` flipped); and
``whole`` with SAC's kernels called from inductor's Python wrapper rather than its C++ one), it
runs ``--updates`` updates untraced and as many under ``torch.profiler``, in three rounds whose
order of forms reverses every other round (:func:`forms_split`), and splits each update's wall
time into:

- **GEMM**: the matrix products (aten mm / addmm / bmm / baddbmm / oneDNN's kernels),
  their own time, with the FLOPs they did (``FlopCounterMode``) over it: the rate GEMMs of these
  shapes reach, against the 1024^3 GEMM rate measured in the same run;
- **fused kernels**: inductor's generated C++ loops (the elementwise work of the compiled
  updates), any other aten op's own time, and a compiled program's own event (its wrapper's code
  between its kernels, with the profiler's cost of each kernel's event);
- **outside the ops**: the wall time no op accounts for: Python, the dispatcher, the optimizer's
  bookkeeping, the profiler's own cost (so this share is an upper bound), and the own time of the
  events that time Python rather than an op (:data:`OUTSIDE`: ``grd_viz::mm``, the Python that
  calls oneDNN's kernel; dynamo's cache lookup and compiled region; AOT autograd's wrappers).

Before the forms, at each thread count, SAC's update untraced with a clock read on each side of
its program's entry: the time outside the program, with no profiler's cost in it, for steady calls
whose code calls the program itself (the default) and through AOT autograd's runtime wrapper
(:func:`outside_program`; ``--only-outside`` runs this alone and writes
``bench/out/profile-outside.txt``). Then what dynamo's entry costs SAC's update as one program:
its steady calls (the default) timed against the same program with each call through dynamo's
entry, the frame evaluation with its guard check (:func:`dynamo_entry`); and that program with
its kernels called from inductor's C++ wrapper, the default, against the same called from Python
(:func:`cpp_vs_python`). Every program here compiles with inductor's kernel profile
(``TORCHINDUCTOR_CPP_ENABLE_KERNEL_PROFILE``): each fused loop records an event, and so does each
product that the C++ wrapper calls through aten's C shims, which would otherwise run inside the
wrapper's own event as if it were a loop.

The floor assumes every FLOP runs at the 1024^3 rate; the GEMMs' own rate at the update's
shapes, and the time outside GEMMs, say how far the update can come to it. Writes
``bench/out/profile.txt``.
"""

from __future__ import annotations

import argparse
import inspect
import os
import sys
import time
from pathlib import Path
from unittest import mock

os.environ.setdefault("MUJOCO_GL", "egl")
# inductor's loops, and the products its C++ wrapper calls, each record a profiler event (read at
# compile time: every program here compiles with it, into its own cache entries)
os.environ["TORCHINDUCTOR_CPP_ENABLE_KERNEL_PROFILE"] = "1"
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import throughput as T  # noqa: E402
import torch  # noqa: E402
from torch.profiler import ProfilerActivity, profile  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from grd_viz.fast import compiling, gemm, sac_grads  # noqa: E402

OUT = Path(__file__).resolve().parent / "out" / "profile.txt"
GEMM = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "aten::_addmm_activation", "mkldnn::",
        "aten::mkldnn_", "aten::_mkl_linear", "extern_kernels.mm", "extern_kernels.addmm", "extern_kernels.bmm",
        "aoti_torch_cpu_mm", "aoti_torch_cpu_addmm", "aoti_torch_cpu_bmm", "aoti_torch_cpu_baddbmm")
"""The products' events: aten's and oneDNN's ops, and the C shims through which a C++ wrapper calls aten's."""


OUTSIDE = ("grd_viz::", "TorchDynamo Cache Lookup", "Torch-Compiled Region", "Pregraph bytecode",
           "AOTDispatcher Runtime Wrapper")
"""The events whose own time is Python and dispatch, not an op's work: grd_viz.fast.gemm's operator
(the Python around oneDNN's kernel, a child event), dynamo's entry (its cache lookup with the guard
check, the compiled region around the program, its bytecode before the graph) and AOT autograd's
runtime wrappers."""


def _is_gemm(name: str) -> bool:
    return any(name.startswith(g) for g in GEMM)


def split(update, n: int) -> dict:
    """One update's wall time split into GEMM, other ops and the time outside any op (medians
    would need one trace per update; the trace's totals over ``n`` updates, per update), with
    each event's own time per update."""
    for _ in range(3):
        update()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        t = time.perf_counter()
        for _ in range(n):
            update()
        wall = (time.perf_counter() - t) / n
    gemm = other = 0.0
    own: dict[str, float] = {}
    for e in prof.key_averages():
        self_s = e.self_cpu_time_total / 1e6 / n
        if _is_gemm(e.key):
            gemm += self_s
        elif not e.key.startswith(OUTSIDE):  # else outside the ops, with Python and dispatch
            other += self_s
        own[e.key] = own.get(e.key, 0.0) + self_s
    return {"wall": wall, "gemm": gemm, "other": other, "outside": max(wall - gemm - other, 0.0), "own": own}


def forms_split(update, n: int, rounds: int = 3) -> dict[str, dict]:
    """Each of :data:`FORMS` (set by :func:`setting`) timed untraced and split (:func:`split`),
    in :func:`throughput.alternating` rounds of ``n // rounds`` updates each, so that a slow patch
    of the machine falls on every form: form -> the means over its rounds, with ``plain``, the
    untraced time per update."""
    per = max(n // rounds, 1)
    acc = {form: {"plain": 0.0, "wall": 0.0, "gemm": 0.0, "other": 0.0, "outside": 0.0, "own": {}} for form in FORMS}

    def one_round(form):
        def run():
            setting(FORMS[form])
            a = acc[form]
            a["plain"] += untraced(update, per) / rounds
            s = split(update, per)
            for k in ("wall", "gemm", "other", "outside"):
                a[k] += s[k] / rounds
            for k, v in s["own"].items():
                a["own"][k] = a["own"].get(k, 0.0) + v / rounds
        return run

    try:
        T.alternating({form: one_round(form) for form in FORMS}, rounds, 1)
    finally:
        setting({})
    return acc


def untraced(update, n: int) -> float:
    for _ in range(3):
        update()
    t = time.perf_counter()
    for _ in range(n):
        update()
    return (time.perf_counter() - t) / n


def gemm_flops(update, flops: float) -> float:
    """The FLOPs of the products a compiled update calls as GEMMs: ``flops`` (the update's,
    ``T.count_flops``) less those of the small products the program writes as loops
    (``gemm.as_loop``). The program's function runs eagerly (``force_eager``), counted once as it
    is, once with each product choosing as it does inside the program (``gemm.loop_form``), where
    a loop counts none."""
    def counted() -> float:
        with torch.compiler.set_stance("force_eager"), FlopCounterMode(display=False) as fc:
            update()
        return float(fc.get_total_flops())

    called = counted()
    with mock.patch.object(gemm, "as_loop", gemm.loop_form):
        return flops - (called - counted())


def report(name: str, s: dict, flops: tuple[float, float], rate: float) -> list[str]:
    """``s``: a form's :func:`forms_split`; ``flops``: the update's (all of them matrix products at
    these sizes: ``T.count_flops``), and those of its products that run as GEMMs (:func:`gemm_flops`)."""
    plain = s["plain"]
    flops, g_flops = flops
    top = sorted(s["own"].items(), key=lambda kv: -kv[1])[:8]
    floor = flops / rate
    lines = [f"{name}: {flops / 1e9:.3f} GFLOP, {plain * 1e3:.2f} ms untraced ({plain / floor:.2f}x its floor of "
             f"{floor * 1e3:.2f} ms at {rate / 1e9:.0f} GFLOP/s); traced {s['wall'] * 1e3:.2f} ms:",
             f"  GEMM          {s['gemm'] * 1e3:7.2f} ms ({s['gemm'] / s['wall']:.0%}): {g_flops / 1e9:.3f} GFLOP at "
             f"{g_flops / max(s['gemm'], 1e-12) / 1e9:.0f} GFLOP/s, {g_flops / max(s['gemm'], 1e-12) / rate:.2f}x "
             f"the 1024^3 rate",
             f"  other ops     {s['other'] * 1e3:7.2f} ms ({s['other'] / s['wall']:.0%}): fused loops (with "
             f"the {(flops - g_flops) / 1e9:.3f} GFLOP of the small products written as loops), elementwise, copies",
             f"  outside ops   {s['outside'] * 1e3:7.2f} ms ({s['outside'] / s['wall']:.0%}): Python, dispatch, "
             f"the profiler itself",
             f"  if every GEMM ran at the 1024^3 rate and nothing else took time: "
             f"{g_flops / rate * 1e3:.2f} ms; with the other ops as they are: "
             f"{(g_flops / rate + s['other']) * 1e3:.2f} ms ({(g_flops / rate + s['other']) / floor:.2f}x the floor)",
             "  largest own times: " + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in top)]
    return lines


def dynamo_entry(sac, rounds: int = 12, per_round: int = 50) -> list[str]:
    """What dynamo's entry costs SAC's update as one program, which its steady calls skip
    (``compiling.STEADY``): the update called steady (the default) against the same program with
    each call through dynamo's entry (the frame evaluation with its cache lookup and guard check),
    in alternating rounds; then the guard check alone, right after an update (its data out of the
    caches) and again at once (in them). ``sac``: one update. Reads dynamo's cache entries, a
    private API: where this torch lacks it, says so."""
    try:
        from torch._dynamo.eval_frame import _debug_get_cache_entry_list
    except ImportError:
        return ["  dynamo's entry: this torch has no cache-entry list to read"]
    try:
        t = T.forms_in_rounds({"dynamo": FORMS["whole, each call through dynamo's entry"], "steady": {}}, setting,
                              sac, rounds, per_round)
    finally:
        setting({})
    seen: dict = {}
    real = sac_grads.WHOLE_UPDATE
    names = list(inspect.signature(sac_grads.whole_update).parameters)

    def keep(*args):  # the program's arguments of one real update
        seen.update(zip(names, args))
        return real(*args)

    sac_grads.WHOLE_UPDATE = keep
    try:
        sac()
    finally:
        sac_grads.WHOLE_UPDATE = real
    if not seen:
        return ["  dynamo's entry: the update did not run as one compiled program"]
    with torch.no_grad():  # the update's grad mode, which its guards check
        entries = [e for e in _debug_get_cache_entry_list(sac_grads.whole_update.__code__)
                   if e.guard_manager.check(seen)]
        if not entries:
            return ["  dynamo's entry: no compiled program matched the update's arguments"]
        after, again = [], []
        for _ in range(100):
            sac()
            for out in (after, again):
                t0 = time.perf_counter()
                entries[0].guard_manager.check(seen)
                out.append(time.perf_counter() - t0)
    s, d = t["steady"], t["dynamo"]
    return [f"  steady calls / each call through dynamo's entry (alternating rounds of {per_round}): "
            f"{s['s'] * 1e3:.2f} / {d['s'] * 1e3:.2f} ms, {s['vs']:.3f} (rounds {s['vs_min']:.3f}-{s['vs_max']:.3f}): "
            f"the entry {(d['s'] - s['s']) * 1e3:.2f} ms, {(d['s'] - s['s']) / d['s']:.0%} of the update through it; "
            f"its guard check alone {np.median(after) * 1e6:.0f} us right after an update, "
            f"{np.median(again) * 1e6:.0f} us again at once"]


def outside_program(sac, n: int = 400) -> list[str]:
    """SAC's update untraced, with a clock read on each side of its program's entry (the
    compiled kernels, which its C++ wrapper calls with no Python between them): the time outside
    the program per update, split into before and after it. No profiler runs, so none of its own
    cost is in it; the two clock reads and the wrapper around the entry add a few microseconds.
    Two forms in alternating pairs of updates (the second of each pair timed): steady calls whose
    code calls the program itself (the default, ``compiling.DIRECT``) and the same through AOT
    autograd's runtime wrapper. ``sac``: one update. Finds the program through inductor's
    ``CompiledFxGraph``, a private class: where this torch lacks it, says so."""
    try:
        from torch._inductor.output_code import CompiledFxGraph
    except ImportError:
        return ["  outside its program: this torch has no CompiledFxGraph to time"]
    seen: list = []
    real_call = CompiledFxGraph.__call__

    def spy(self, inputs):
        seen.append(self)
        return real_call(self, inputs)

    with mock.patch.object(CompiledFxGraph, "__call__", spy):
        sac()
    if len(seen) != 1 or getattr(seen[0], "current_callable", None) is None:
        return [f"  outside its program: the update ran {len(seen)} compiled programs, not one"]
    graph, clock, marks = seen[0], time.perf_counter_ns, []
    entry = graph.current_callable

    def timed(args):
        t0 = clock()
        out = entry(args)
        marks.append((t0, clock()))
        return out

    graph.current_callable = timed
    calls: dict[bool, list] = {True: [], False: []}
    was = compiling.DIRECT
    try:
        for direct in (False, True):  # each form's first steady calls (the probe among them)
            compiling.DIRECT = direct
            for _ in range(4):
                sac()
        for i in range(4 * n):
            direct = (i // 2) % 2 == 0
            compiling.DIRECT = direct
            marks.clear()
            t0 = clock()
            sac()
            t1 = clock()
            if i % 2 and len(marks) == 1:
                calls[direct].append((t0, marks[0][0], marks[0][1], t1))
    finally:
        graph.current_callable = entry
        compiling.DIRECT = was
    if min(len(v) for v in calls.values()) < n:
        return [f"  outside its program: {min(len(v) for v in calls.values())} of {n} updates ran it"]
    q = lambda v: f"{np.median(v):.0f} us (quartiles {np.percentile(v, 25):.0f}-{np.percentile(v, 75):.0f})"  # noqa: E731
    lines, outside = [], {}
    for direct, label in ((True, "calling its program from dynamo's code (the default)"),
                          (False, "through AOT autograd's runtime wrapper")):
        c = np.array(calls[direct], dtype=np.float64) / 1e3
        whole, before, after = c[:, 3] - c[:, 0], c[:, 1] - c[:, 0], c[:, 3] - c[:, 2]
        out = outside[direct] = before + after
        lines.append(f"  untraced, outside its program, {label} ({len(c)} updates in alternating pairs, a clock "
                     f"read on each side of its entry): {q(out)} per update of {np.median(whole) / 1e3:.2f} ms, "
                     f"{np.median(out / whole):.1%} of it (quartiles {np.percentile(out / whole, 25):.1%}-"
                     f"{np.percentile(out / whole, 75):.1%}); before it {q(before)}, after it {q(after)}")
    lines.append(f"  outside its program, the default / through the wrapper: "
                 f"{np.median(outside[True]) / np.median(outside[False]):.2f}x")
    return lines


FORMS = {"parts": {"whole": False}, "whole": {}, "whole, each call through dynamo's entry": {"steady": False},
         f"whole, {T.other_kernel()[0]}": {"onednn": T.other_kernel()[1]},
         "whole, SAC's kernels called from Python": {"cpp": False}}
"""form -> the change it makes to the default setting (:data:`DEFAULT`, :func:`setting`)."""


DEFAULT = {"whole": True, "onednn": gemm.ONEDNN, "cpp": True, "steady": True}
"""The default setting: one program, called steady, oneDNN's products where this torch has them
(as imported, before a form switches them off), SAC's kernels called from C++."""


def setting(change: dict) -> None:
    """:data:`DEFAULT` with ``change``: ``whole`` (``compiling.WHOLE``), ``onednn``
    (``gemm.ONEDNN``), ``cpp`` (SAC's ``CompiledPart.cpp_wrapper``), ``steady``
    (``compiling.STEADY``)."""
    f = {**DEFAULT, **change}
    compiling.WHOLE, gemm.ONEDNN, sac_grads.WHOLE_UPDATE.cpp_wrapper = f["whole"], f["onednn"], f["cpp"]
    compiling.STEADY = f["steady"]


def cpp_vs_python(update, rounds: int = 12, per_round: int = 50) -> list[str]:
    """SAC's program with its kernels called from C++ (the default, ``CompiledPart.cpp_wrapper``)
    against the same called from Python, in alternating rounds."""
    try:
        t = T.forms_in_rounds({"python": FORMS["whole, SAC's kernels called from Python"], "cpp": {}}, setting,
                              update, rounds, per_round)
    finally:
        setting({})
    c, p = t["cpp"], t["python"]
    return [f"  its kernels called from C++ (the default) / from Python (alternating rounds of {per_round}): "
            f"{c['s'] * 1e3:.2f} / {p['s'] * 1e3:.2f} ms, {c['vs']:.3f} (rounds {c['vs_min']:.3f}-{c['vs_max']:.3f})"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="HalfCheetah-v5")
    ap.add_argument("--updates", type=int, default=30)
    ap.add_argument("--warmup", type=int, default=5000, help="random steps in the buffer")
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    ap.add_argument("--only-outside", action="store_true",
                    help="only SAC's update's time outside its program; writes bench/out/profile-outside.txt")
    a = ap.parse_args()
    lines = [f"torch {torch.__version__}, env {a.env}, {a.updates} updates each (SAC: 4x as many)"]
    cfg, _, dense, dbuf, _, drng = T.setup(a.env, "sac-dense", a.warmup, 20)
    tb = dbuf.sample_transitions(cfg.batch_size, drng)

    def sac():
        dense.sac.update(tb.obs, tb.act, tb.dense, tb.next_obs, tb.done)

    if not a.only_outside:
        _, _, agent, buf, _, rng = T.setup(a.env, "grd", a.warmup, 5)

        def grd():
            agent.update(buf, rng)

        grd_flops, sac_flops = T.count_flops(grd, agent), T.count_flops(sac, dense)
        grd_flops, sac_flops = (grd_flops, gemm_flops(grd, grd_flops)), (sac_flops, gemm_flops(sac, sac_flops))
    for threads in (int(t) for t in a.threads.split(",")):
        torch.set_num_threads(threads)
        rate = T.matmul_rate()
        small = T.matmul_rate(n=256, reps=200)
        mkl = T.matmul_rate(mm=torch.mm)
        lines.append(f"--- {threads} thread(s); GEMM rates of the updates' kernel (grd_viz.fast.gemm) measured here: "
                     f"1024^3 {rate / 1e9:.0f} GFLOP/s, 256^3 {small / 1e9:.0f} GFLOP/s ({small / rate:.2f}x); "
                     f"MKL's (torch.mm) 1024^3 {mkl / 1e9:.0f} GFLOP/s. Each floor below is at the first.")
        lines.append("SAC update [whole]:")
        lines += outside_program(sac)
        if a.only_outside:
            continue
        lines += dynamo_entry(sac)
        lines += cpp_vs_python(sac)
        for what, update, n, flops in (("GRD full update", grd, a.updates, grd_flops),
                                       ("SAC update", sac, a.updates * 4, sac_flops)):
            for form, s in forms_split(update, n).items():
                lines += report(f"{what} [{form}]", s, flops, rate)
    out = OUT.with_name("profile-outside.txt") if a.only_outside else OUT
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
