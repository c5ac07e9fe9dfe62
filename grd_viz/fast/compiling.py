"""``torch.compile`` for the hand-written updates, with a fallback that never stops a run.

The SAC update (:mod:`grd_viz.fast.sac_grads`) and GRD's generative model step
(:mod:`grd_viz.fast.grd_grads`) are written as pure functions that return gradients. A
:class:`CompiledPart` runs such a function through inductor while its owner's ``compiled`` flag
holds (``TrainConfig.compile``); the first failure (no C++ compiler, an unsupported op) is said
once on stderr, turns the owner's flag off and the function runs eagerly from then on. A bug in
the function itself fails eagerly too, so it is not hidden.

A part runs *steady* (:data:`STEADY`): once dynamo has run it twice in a row for an owner with the
same :func:`steady_key` and torch state, the calls that follow with them call dynamo's compiled
code for it directly, without dynamo's entry (its guard check and its frame hook). ``docs/design.md`` says
what the key holds and what it leaves to :func:`forget`. Where AOT autograd's runtime wrapper around the
program passes its inputs and outputs through as they are (:data:`DIRECT`), that code calls inductor's
program itself.
"""

from __future__ import annotations

import importlib
import inspect
import sys
import types
import warnings
import weakref
from collections.abc import Callable
from typing import Any, NamedTuple

import torch

from grd_viz.fast import gemm

HAND_GRADS = True
"""The one switch of the speed layer: whether ``SAC.update`` and a compiled ``GRD.update`` use the
hand-written gradients (else both take their autograd reference)."""

WHOLE = True
"""Whether a compiled update is one program (its parts, the Adam steps and the Polyak step
together); else its parts are compiled and the Adam steps run between them (``adam_step``).
``bench/throughput.py`` times the two side by side."""

STEADY = True
"""Whether a compiled part, called again for the same owner with the same :func:`steady_key`,
calls the code dynamo compiled for it directly (:class:`CompiledPart`); else every call goes
through dynamo's entry. ``bench/throughput.py`` times the two side by side."""

DIRECT = True
"""Whether a steady call's code calls inductor's program itself rather than through AOT autograd's
runtime wrapper, where a probe of one call finds that the wrapper hands the program the code's
arguments and returns the program's outputs, each the same object (:func:`_direct`); else, or where
the probe finds otherwise, through the wrapper. ``bench/throughput.py`` times the two side by side."""

SWITCH_MODULES = ("grd_viz.fast.gemm", "grd_viz.fast.sac_grads", "grd_viz.fast.grd_grads", "grd_viz.fast.optim",
                  "grd_viz.model.networks")
"""The modules whose upper-case settings (bools, numbers, strings) the compiled updates read while
they are traced: a program is specialised to their values, so they are part of :func:`steady_key`."""

_SWITCHES: list[tuple[dict, str]] = []  # (a module's namespace, a setting's name)
_SCALARS = (bool, int, float, str)


def _switches() -> list:
    if not _SWITCHES:
        for name in SWITCH_MODULES:
            space = vars(importlib.import_module(name))
            _SWITCHES.extend((space, k) for k, v in space.items() if k.isupper() and type(v) in _SCALARS)
    return [space[k] for space, k in _SWITCHES]


def _layout(a: Any) -> Any:
    """What a program compiled for ``a`` depends on: a tensor's layout (not its values), a plain
    list's or tuple's items' layouts, a number's or string's value, any other object itself (by
    identity: an optimizer's ``AdamSlots``, whose tensors are the optimizer's own)."""
    if isinstance(a, torch.Tensor):
        return (type(a), a.dtype, a.device, a.shape, a.stride(), a.requires_grad)
    if type(a) in (list, tuple):
        return [_layout(x) for x in a]
    if a is None or type(a) in _SCALARS:
        return a
    return _Same(a)


class _Same:
    """An object in a key, equal only to itself (held, so that no other object takes its id)."""

    __slots__ = ("obj",)

    def __init__(self, obj: Any):
        self.obj = obj

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Same) and other.obj is self.obj

    def __hash__(self) -> int:
        return id(self.obj)


def steady_key(owner: Any, args: tuple) -> tuple:
    """All that a part's compiled program, once traced for ``owner`` and ``args``, takes as fixed,
    but torch's global state (:func:`_global_state`): the owner's own settings (its attributes that
    are bools, numbers or strings: SAC's gamma, tau, target entropy), the layout of each argument
    (:func:`_layout`), the settings of :data:`SWITCH_MODULES` and inference mode. The owner's
    modules and parameters are read by the program at each call; their shapes are fixed when the
    owner is made (``load_state_dict`` copies into them). What the key leaves out (a patched
    function of those modules, a change of ``torch.compile``'s settings) needs :func:`forget`."""
    return ([v for v in vars(owner).values() if type(v) in _SCALARS], _layout(args), _switches(),
            torch.is_inference_mode_enabled())


def _global_state() -> Any:
    """Torch's global state as dynamo's guards check it (grad mode, the thread count, autocast,
    the default dtype, deterministic algorithms, ...): an object whose ``check()`` says whether the
    state is still the one it was made in. Dynamo's own, a private API: None where this torch
    lacks it (then there is no steady path)."""
    try:
        return torch._C._dynamo.guards.GlobalStateGuard()
    except (AttributeError, RuntimeError, TypeError):  # pragma: no cover - another torch
        return None


def _stance() -> Any:
    """Dynamo's compiler stance (``torch.compiler.set_stance``), a private object; None where this
    torch lacks it (then there is no steady path)."""
    if not _STANCE:
        try:
            from torch._dynamo.eval_frame import _stance as stance
        except ImportError:  # pragma: no cover - another torch
            stance = None
        _STANCE.append(stance)
    return _STANCE[0]


_STANCE: list = []


def _plain_dispatch() -> bool:
    """No dispatch or torch-function mode (a FLOP counter) is active and the compiler's stance is
    the default one (``torch.compiler.set_stance``): the states in which dynamo runs its compiled
    code as it is, and so may the steady path."""
    stance = _STANCE[0] if _STANCE else _stance()
    try:
        return (torch._C._len_torch_dispatch_stack() == 0 and not torch._C._is_torch_function_mode_enabled()
                and stance.stance == "default" and not stance.skip_guard_eval_unsafe
                and not torch.compiler.is_compiling())
    except AttributeError:  # pragma: no cover - another torch: no steady path
        return False


def _front_entry(fn: Callable, names: list[str], call_args: tuple) -> Callable | None:
    """After dynamo has run ``fn`` on ``call_args``: the code it compiled for them as a plain
    function, or None. The entry dynamo ran is the first of the code's cache entries (it keeps them
    most recent first); it is taken only where its own guards pass for these arguments and its code
    calls no resumed frame (a graph break, which would then run eagerly). Reads dynamo's cache
    entries, a private API: where this torch lacks it, None (every call goes through dynamo)."""
    try:
        from torch._dynamo.eval_frame import _debug_get_cache_entry_list
        entries = _debug_get_cache_entry_list(fn.__code__)
        if not entries:
            return None
        entry = entries[0]
        code = entry.code
        if code.co_freevars or any(n.startswith("__resume_at") for n in code.co_names):
            return None
        if not entry.guard_manager.check(dict(zip(names, call_args))):
            return None
        return types.FunctionType(code, fn.__globals__, fn.__name__, fn.__defaults__)
    except Exception:  # noqa: BLE001 - any surprise of a private API: no steady path, never a failed call
        return None


def _direct(entry: Callable, call_args: tuple) -> tuple[Any, Callable | None]:
    """Runs ``entry`` (:func:`_front_entry`'s function) on ``call_args`` once, as a probe, and
    returns its result with the same code calling inductor's program (a ``CompiledFxGraph``) itself,
    or None where the probe finds that AOT autograd's runtime wrapper between the code and the
    program does anything to what passes through it: the code's call must run exactly one program,
    hand the wrapper the very tensors the program gets, in order (no parameters added, no RNG
    state, no effect tokens), and get back the program's outputs themselves (no output made again
    as a view, no input's mutation applied after it, no autograd). The wrapper left out is Python:
    its checks and bookkeeping, and dynamo's frame hook around it. Reads dynamo's and inductor's
    private objects: where this torch lacks them, None."""
    code = entry.__code__
    names = [n for n in code.co_names if n.startswith("__compiled_fn")]
    try:
        from torch._inductor.output_code import CompiledFxGraph
    except ImportError:  # pragma: no cover - another torch
        CompiledFxGraph = None
    if len(names) != 1 or CompiledFxGraph is None or names[0] not in entry.__globals__:
        return entry(*call_args), None
    name, wrapper, seen = names[0], entry.__globals__[names[0]], []
    program_call = CompiledFxGraph.__call__

    def program(graph, inputs):  # what the program gets and gives
        given = list(inputs)
        out = program_call(graph, inputs)
        seen.append(("program", graph, given, out))
        return out

    def wrapped(*args):  # what the wrapper gets and gives
        out = wrapper(*args)
        seen.append(("wrapper", args, out))
        return out

    space = dict(entry.__globals__)
    space[name] = wrapped
    probe = types.FunctionType(code, space, entry.__name__, entry.__defaults__)
    CompiledFxGraph.__call__ = program
    try:
        out = probe(*call_args)
    finally:
        CompiledFxGraph.__call__ = program_call
    if [s[0] for s in seen] != ["program", "wrapper"]:
        return out, None
    (_, graph, given, produced), (_, args, returned) = seen
    if not (len(given) == len(args) and all(a is b for a, b in zip(given, args))
            and type(produced) in (list, tuple) and type(returned) in (list, tuple)
            and len(produced) == len(returned) and all(a is b for a, b in zip(produced, returned))):
        return out, None
    hand_on = type(returned)  # a Python wrapper's tuple, which AOT autograd's wrapper hands on as a list
    space[name] = lambda *args: hand_on(graph(list(args)))
    return out, types.FunctionType(code, space, entry.__name__, entry.__defaults__)


class _Steady(NamedTuple):
    """What :class:`CompiledPart` keeps for an owner's steady calls."""

    form: bool  # the compiled form it was seen with: the C++ wrapper's flag
    key: tuple  # its steady_key
    state: Any  # torch's global state then (_global_state)
    code: Callable | bool | None  # dynamo's compiled code: None before the key repeats, False where there is none
    direct: Callable | bool | None  # the same code calling the program itself: None before its probe, False: none


_PARTS: weakref.WeakSet = weakref.WeakSet()


def forget() -> None:
    """Drop every part's steady calls: each part's next call goes through dynamo's entry again."""
    for part in list(_PARTS):
        part._steady.clear()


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
        self._names = list(inspect.signature(fn).parameters)
        self._steady: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # owner -> _Steady
        _PARTS.add(self)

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
            # fallback_random: a random op in a part (SAC's noise) draws aten's numbers, the eager
            # path's, not inductor's own generator's
            options: dict[str, Any] = {"cpp.dynamic_threads": True, "size_asserts": False,
                                       "alignment_asserts": False, "fallback_random": True}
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
        only where that fails too does ``fn`` run eagerly: one line on stderr either way.

        With :data:`STEADY`, a call whose owner, compiled form, :func:`steady_key` and torch state
        are those of the last two calls, both through dynamo, calls the code dynamo ran for them
        (:func:`_front_entry`) directly: the same program on the same tensors, without dynamo's
        entry. Any other call goes through dynamo, which recompiles where its guards fail. (A key
        is taken up when it repeats, so that arguments whose layout changes at every call, a
        model step's padded trajectories in an env that ends episodes early, pay no capture.) The
        first steady call is a probe (:func:`_direct`); where it finds AOT autograd's wrapper
        passing all through as it is, the calls after it call the program from that code
        themselves (:data:`DIRECT`)."""
        if getattr(owner, "compiled", False):
            steady, kept, wrapper = STEADY and _plain_dispatch(), None, self.cpp_wrapper
            if steady:
                try:
                    kept = self._steady.get(owner)
                except TypeError:  # an owner that cannot be weakly referenced: no steady path
                    steady = False
            try:
                same = False
                if steady:
                    # the key's layouts hold the arguments' device, so the wrapper flag is the form
                    key = steady_key(owner, args)
                    same = kept is not None and kept.form == wrapper and kept.key == key and kept.state.check()
                    if same and kept.code:
                        if not DIRECT or kept.direct is False:
                            return kept.code(owner, *args)
                        if kept.direct:
                            return kept.direct(owner, *args)
                        out, direct = _direct(kept.code, (owner, *args))  # the third steady call: its probe
                        self._steady[owner] = kept._replace(direct=direct or False)
                        return out
                out = self.compiled(_device(args))(owner, *args)
                if steady and owner.compiled:
                    state = kept.state if same else _global_state()
                    if state is None:  # a torch without dynamo's global-state guard: no steady path
                        self._steady.pop(owner, None)
                    elif not same:  # seen once
                        self._steady[owner] = _Steady(wrapper, key, state, None, None)
                    elif kept.code is None:  # the second call in a row with this key: its code, or False: none
                        code = _front_entry(self.fn, self._names, (owner, *args)) or False
                        self._steady[owner] = kept._replace(code=code)
                return out
            except Exception as e:  # noqa: BLE001 - inductor raises many kinds; eager below re-raises real bugs
                if self.cpp_wrapper and _device(args) == "cpu":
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


def _device(args: tuple) -> str:
    """The device type of the first tensor argument (the CPU where there is none)."""
    return next((a.device.type for a in args if isinstance(a, torch.Tensor)), "cpu")


def _first_line(e: Exception) -> str:
    """``Kind: the first line of its message``, at most 160 characters of it."""
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0][:160] if text else ''}"
