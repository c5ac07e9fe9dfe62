"""Throughput of the GRD trainer on HalfCheetah-v5, side by side with Stable-Baselines3's SAC.

    python bench/throughput.py [--steps 300] [--env HalfCheetah-v5]

Measures, in one run on this machine:
  1. grd-viz GRD: environment steps/s with one full update per step after warm-up
     (SAC + phi_rew on M trajectories + phi_dyn + phi_cau), and the SAC part alone;
  2. Stable-Baselines3 SAC and SBX's (SB3 in JAX, jitted), same env, 256-256 networks, batch
     256, one update per step, against ``--method sac-dense`` (the trainer's own loop,
     ``grd_viz.learn.trainer.train``, as SB3's and SBX's ``learn``) in alternating rounds at 1
     and 2 threads, and at 1 thread again with each process held to one CPU;
  3. the FLOPs of one GRD update (counted by torch's FlopCounterMode, forward + backward) and
     the machine's measured float32 matmul rate of the updates' own kernel (``grd_viz.fast.gemm``),
     i.e. the compute floor of an update; the updates with the other kernel's products beside the
     default's (:func:`other_kernel`: MKL's and oneDNN's, by the CPU) and
     with a GEMM call for each small product beside its loop (``gemm.LOOPS``), and with each
     call of their programs through dynamo's entry beside steady calls (``compiling.STEADY``), and
     with each steady call through AOT autograd's runtime wrapper beside the program called from
     dynamo's code itself (``compiling.DIRECT``); the
     SAC update with its twin critics stacked beside member by member (``sac_grads.MEMBERS``) and
     its program called from Python beside C++ (``CompiledPart.cpp_wrapper``); the forms in rounds
     whose order reverses every other round, each ratio the median of its rounds' ratios;
  4. where a step of the GRD loop goes: acting, the env step and store, the update;
  5. two sweep trials at one thread each, run side by side (``cpus_per_trial = 1``), for
     ``--method sac-dense`` and for SBX (``--only-trials``: this alone; ``--only-peers``: 2. alone).
Prints the ratios. Needs the [bench] extra (stable-baselines3, sbx-rl).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from grd_viz.config import TrainConfig  # noqa: E402
from grd_viz.envs.make import describe, make_env  # noqa: E402
from grd_viz.fast import compiling, gemm, sac_grads  # noqa: E402
from grd_viz.fast.perf import keep_freed_memory  # noqa: E402
from grd_viz.learn import devices  # noqa: E402
from grd_viz.learn.agent import Agent  # noqa: E402
from grd_viz.learn.buffer import ReplayBuffer  # noqa: E402
from grd_viz.model import networks  # noqa: E402

keep_freed_memory()  # as grd_viz.learn.trainer.train does (the SB3 runs below get it too)
# the forms below switch each update among many compiled programs, and dynamo compiles each anew
# at another thread count: more programs per function than dynamo's default limit
torch._dynamo.config.recompile_limit = 64


def matmul_rate(n: int = 1024, reps: int = 20, tries: int = 3, mm=gemm.mm) -> float:
    """Measured float32 GEMM FLOP/s (square n x n), the best of a few tries, of ``mm``: by default
    the updates' own product (``grd_viz.fast.gemm.mm``, oneDNN's kernel where it is the faster),
    so a floor is the update's FLOPs at the best rate this machine's kernels reach;
    ``torch.mm`` gives MKL's."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    mm(a, b)
    best = 0.0
    for _ in range(tries):
        t = time.perf_counter()
        for _ in range(reps):
            mm(a, b)
        best = max(best, 2 * n ** 3 * reps / (time.perf_counter() - t))
    return best


def filled_buffer(env, spec, n_steps: int, rng) -> ReplayBuffer:
    buf = ReplayBuffer(10 * n_steps, spec.obs_dim, spec.act_dim)
    obs, _ = env.reset(seed=0)
    for _ in range(n_steps):
        obs = step_into(env, buf, obs, rng.uniform(spec.action_low, spec.action_high).astype(np.float32))
    return buf


def step_into(env, buf: ReplayBuffer, obs, action):
    """One env step stored in the buffer (closing the episode at its end); returns the next obs."""
    nxt, R, term, trunc, info = env.step(action)
    buf.add(obs, action, nxt, term, info["dense_reward"])
    if term or trunc:
        buf.end_episode(R)
        return env.reset()[0]
    return nxt


def setup(env_id: str, method: str, warm: int, warm_updates: int, device: str = "cpu"):
    """An agent of ``method`` on ``device``, a buffer of ``warm`` random steps, a reset env, warmed updates."""
    cfg = TrainConfig(env=env_id, method=method, progress=False, device=device)
    env = make_env(env_id)
    spec = describe(env, env_id, {})
    rng = np.random.default_rng(0)
    agent = Agent(cfg, spec, devices.resolve(device), compiled_acting=True)  # as the trainer's
    buf = filled_buffer(env, spec, warm, rng)
    obs, _ = env.reset(seed=1)
    for _ in range(warm_updates):  # warm the allocator
        agent.update(buf, rng)
    return cfg, env, agent, buf, obs, rng


def floor_rounds(updates: dict, rounds: int, per_round: int) -> dict:
    """Update times against the compute floor, in alternating rounds: each round times the float32
    GEMM rate, then ``per_round`` calls of each update in turn, so that a slow patch of a shared
    machine slows all of them and the per-round ratios stay honest. ``updates``: name -> (fn,
    FLOPs). Medians over rounds, per name."""
    rec = {k: ([], [], []) for k in updates}
    for _ in range(rounds):
        rate = matmul_rate(reps=10, tries=2)
        for k, (update, flops) in updates.items():
            t = time.perf_counter()
            for _ in range(per_round):
                update()
            dt = (time.perf_counter() - t) / per_round
            times, rates, ratios = rec[k]
            times.append(dt), rates.append(rate), ratios.append(dt * rate / flops)
    med = lambda v: float(np.median(v))  # noqa: E731
    return {k: {"update_s": med(t), "rate": med(r), "ratio": med(q), "ratio_min": min(q), "ratio_max": max(q)}
            for k, (t, r, q) in rec.items()}


def paired_ratios(update, flops: float, pairs: int, n: int = 1024) -> dict:
    """The update against the floor, pair by pair: the GEMM rate (the better of two back-to-back
    n^3 GEMMs, ~14 ms) sampled right before each call. On this shared VM the machine's speed
    decorrelates within a few calls (an update's time correlates with the rate sampled just
    before it at ~0.5, with one sampled a round earlier at ~0.1), so a fine pairing tracks the
    drift that the rounds of :func:`floor_rounds` average over. Median and quartiles of the ratios."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    gemm.mm(a, b)
    ratios, times = [], []
    for _ in range(pairs):
        sample = []
        for _ in range(2):
            t = time.perf_counter()
            gemm.mm(a, b)
            sample.append(time.perf_counter() - t)
        t = time.perf_counter()
        update()
        dt = time.perf_counter() - t
        times.append(dt), ratios.append(dt * (2 * n ** 3 / min(sample)) / flops)
    q1, med, q3 = np.percentile(ratios, [25, 50, 75])
    return {"ratio": float(med), "q1": float(q1), "q3": float(q3), "update_s": float(np.median(times)), "pairs": pairs}


def count_flops(fn, agent: Agent) -> float:
    """FLOPs of ``fn`` (forward + backward), counted on the plain eager PyTorch path: torch's counter
    sees neither the fused oneDNN Linear+ReLU calls nor inside compiled code, which compute the
    same products."""
    owners = (agent.sac, agent.redistributor)
    fused, networks.FUSED = networks.FUSED, False
    compiled = [getattr(o, "compiled", False) for o in owners]
    try:
        for o in owners:
            o.compiled = False
        with FlopCounterMode(display=False) as fc:
            fn()
    finally:
        networks.FUSED = fused
        for o, c in zip(owners, compiled):
            o.compiled = c
    return float(fc.get_total_flops())


def alternating(fns: dict, rounds: int, per_round: int, warm: int = 0) -> dict:
    """Each of ``fns`` (name -> a call) timed in rounds, the order reversed every other round so
    that none always runs after the same one: name -> the per-call times of its rounds. ``warm``:
    untimed calls before each timed run."""
    timed: dict = {k: [] for k in fns}
    for r in range(rounds):
        for k, fn in list(fns.items())[::1 if r % 2 == 0 else -1]:
            for _ in range(warm):
                fn()
            t = time.perf_counter()
            for _ in range(per_round):
                fn()
            timed[k].append((time.perf_counter() - t) / per_round)
    return timed


def forms_in_rounds(forms: dict[str, dict], setting, update, rounds: int, per_round: int) -> dict[str, dict]:
    """Each form (name -> the change it makes to the default setting, which ``setting(change)``
    applies before each of its updates) timed in :func:`alternating` rounds of ``per_round``
    updates after two untimed ones. Name -> "s", the median time of its rounds, and "vs",
    "vs_min", "vs_max": the median and range of its round by round ratio to the first form's time."""
    def form(change):
        def run():
            setting(change)
            update()
        return run

    times = alternating({name: form(change) for name, change in forms.items()}, rounds, per_round, warm=2)
    first = np.array(times[next(iter(forms))])
    out = {}
    for name, v in times.items():
        q = np.array(v) / first
        out[name] = {"s": float(np.median(v)), "vs": float(np.median(q)), "vs_min": float(q.min()),
                     "vs_max": float(q.max())}
    return out


def other_kernel() -> tuple[str, bool]:
    """The products of the kernel the updates do not take on this CPU, which the forms time beside
    the default: its label, and the ``gemm.ONEDNN`` that gives it (oneDNN's where the default is
    MKL's, a CPU without AVX-512, where this torch has it; MKL's where the default is oneDNN's)."""
    if gemm.ONEDNN:
        return "MKL's products in place of oneDNN's", False
    return "oneDNN's products in place of MKL's", gemm.AVAILABLE


def forms_side_by_side(agent, update, rounds: int, per_round: int = 15) -> dict[str, dict]:
    """Eight forms of the full update timed side by side in this process (:func:`forms_in_rounds`):
    one compiled program (the default), the same program with the other kernel's matrix products
    (:func:`other_kernel`: ``gemm.ONEDNN`` flipped, both the model step and the SAC part), the same with a GEMM
    call for each small product that it writes as a loop (``gemm.LOOPS = False``, both parts), the
    same with each call of both programs through dynamo's entry (``compiling.STEADY = False``), the
    same with each steady call through AOT autograd's runtime wrapper (``compiling.DIRECT = False``), its
    compiled hand-written gradients with ``adam_step`` after them (``compiling.WHOLE = False``),
    autograd with the fast layers (fused Linear+ReLU, folded MDN input: ``--no-compile``), autograd
    with their plain reference forms. Except in the kernel's, GEMM and dynamo forms, the SAC part stays
    as it is (compiled, in the same form)."""
    red = agent.redistributor
    fold, fused, was_compiled = networks.MDNDynamics.forward, networks.FUSED, red.compiled
    dnn = gemm.ONEDNN
    default = {"compiled": True, "whole": True, "fast": fused, "forward": fold, "onednn": dnn, "loops": True,
               "steady": True, "direct": True}
    forms = {"compiled": {}, "kernel": {"onednn": other_kernel()[1]}, "gemms": {"loops": False},
             "dynamo": {"steady": False},
             "wrapper": {"direct": False}, "parts": {"whole": False}, "autograd": {"compiled": False},
             "reference": {"compiled": False, "fast": False, "forward": networks.MDNDynamics.forward_concat}}

    def setting(change):
        f = {**default, **change}
        red.compiled, networks.FUSED, networks.MDNDynamics.forward = f["compiled"], f["fast"], f["forward"]
        compiling.WHOLE, gemm.ONEDNN, gemm.LOOPS, compiling.STEADY = f["whole"], f["onednn"], f["loops"], f["steady"]
        compiling.DIRECT = f["direct"]

    try:
        return forms_in_rounds(forms, setting, update, rounds, per_round)
    finally:
        setting({})
        red.compiled = was_compiled


def bench_grd(env_id: str, steps: int, warm: int, rounds: int) -> dict:
    cfg, env, agent, buf, obs, rng = setup(env_id, "grd", warm, 5)
    flops = count_flops(lambda: agent.update(buf, rng), agent)

    def loop(n, update):
        nonlocal obs
        t = time.perf_counter()
        for _ in range(n):
            obs = step_into(env, buf, obs, agent.act(obs))
            update()
        return n / (time.perf_counter() - t)

    sps = loop(steps, lambda: agent.update(buf, rng))
    parts, obs = loop_parts(env, buf, obs, agent, rng, steps)

    # the SAC part alone, on the same batches (redistributed reward, compact state)
    def sac_only():
        tb = buf.sample_transitions(cfg.batch_size, rng)
        r = agent.redistributor.reward(tb.obs, tb.act, tb.next_obs)
        agent.sac.update(agent.policy_obs(tb.obs), tb.act, r, agent.policy_obs(tb.next_obs), tb.done)

    sac_sps = loop(steps, sac_only)

    # the generative model's step (phi_rew + phi_dyn + phi_cau) without the sampling and SAC, on fixed batches
    red = agent.redistributor
    traj = buf.sample_trajectories(cfg.num_trajectories, rng)
    trans = buf.sample_transitions(cfg.batch_size, rng)
    # compiled, the model's update is the full update's program (with c^{s->pi} and r~ of the SAC
    # batch), on these batches
    model_flops = count_flops(lambda: red.update(traj, trans), agent)
    fl = floor_rounds({"full": (lambda: agent.update(buf, rng), flops),
                       "model": (lambda: red.update(traj, trans), model_flops)}, rounds, 10)
    full, model = fl["full"], fl["model"]
    paired = paired_ratios(lambda: agent.update(buf, rng), flops, 15 * rounds)
    forms = forms_side_by_side(agent, lambda: agent.update(buf, rng), rounds)
    return {"sps": sps, "sac_sps": sac_sps, "flops": flops, "model_flops": model_flops, "full": full,
            "model": model, "forms": forms, "paired": paired, "parts": parts}


def loop_parts(env, buf, obs, agent, rng, steps: int):
    """Where a step of the trainer's loop goes: the policy's action, the env step with the
    buffer's store, the update (its batches' sampling inside), each timed in place over ``steps``
    steps; medians in seconds."""
    act, envstore, update = [], [], []
    for _ in range(steps):
        t0 = time.perf_counter()
        a = agent.act(obs)
        t1 = time.perf_counter()
        obs = step_into(env, buf, obs, a)
        t2 = time.perf_counter()
        agent.update(buf, rng)
        t3 = time.perf_counter()
        act.append(t1 - t0), envstore.append(t2 - t1), update.append(t3 - t2)
    return {"act": float(np.median(act)), "env_store": float(np.median(envstore)),
            "update": float(np.median(update))}, obs


def bench_loop(env_id: str, steps: int, warm: int, threads: int, device: str = "cpu",
               method: str = "sac-dense") -> float:
    """The trainer's loop for ``method`` (default ``--method sac-dense``: SAC on the dense reward,
    whole state; ``grd`` for GRD): steps/s with one update per step (act, env step, store,
    sample, update, the metrics' sums and the loop's checks), as ``grd-viz train`` runs it."""
    return loop_rate(env_id, steps, warm, threads, device, method)[0]


def loop_rate(env_id: str, steps: int, warm: int, threads: int, device: str = "cpu",
              method: str = "sac-dense") -> tuple[float, float]:
    """:func:`bench_loop`'s (steps/s, CPUs kept busy): the process's CPU time over the timed
    loop's wall time, all its threads counted. It runs ``grd_viz.learn.trainer.train`` itself:
    ``warm`` steps of random actions (SB3's and SBX's ``learning_starts``), then updates; the
    clock runs from its first log line after the first update (and its compile) to its last, over
    ``steps`` steps, in a run without evaluations or checkpoints between."""
    import tempfile

    from grd_viz.learn.trainer import train

    torch.set_num_threads(threads)
    log = 100
    marks: list[tuple[int, float, float]] = []

    def on_event(kind, rec):
        if kind == "train" and rec["step"] > warm + log:
            if device != "cpu":
                torch.cuda.synchronize()
            marks.append((rec["step"], time.perf_counter(), time.process_time()))

    with tempfile.TemporaryDirectory() as out:
        total = warm + 2 * log + steps
        train(TrainConfig(env=env_id, method=method, steps=total, warmup_steps=warm, eval_episodes=0, log_every=log,
                          checkpoint_every=total, progress=False, threads=threads, device=device, out=out,
                          save_buffer=False), on_event=on_event)
    (s0, t0, c0), (s1, t1, c1) = marks[0], marks[-1]
    return (s1 - s0) / (t1 - t0), (c1 - c0) / (t1 - t0)


def sac_floor(env_id: str, warm: int, rounds: int) -> dict:
    """SAC's update alone (``--method sac-dense``, batch 256) against its compute floor, at the
    1024^3 GEMM rate and at the rate of a GEMM of its own size (256 x 256 x 256)."""
    cfg, env, agent, buf, obs, rng = setup(env_id, "sac-dense", warm, 20)
    tb = buf.sample_transitions(cfg.batch_size, rng)
    update = lambda: agent.sac.update(tb.obs, tb.act, tb.dense, tb.next_obs, tb.done)  # noqa: E731
    flops = count_flops(update, agent)
    out = floor_rounds({"sac": (update, flops)}, rounds, 20)["sac"]
    out["flops"] = flops
    out["rate_small"] = matmul_rate(n=cfg.batch_size, reps=200)
    out["rate_mkl"] = matmul_rate(mm=torch.mm)
    # one compiled program called steady (the default) vs the same with MKL's products vs the same
    # with a GEMM call for each small product it writes as a loop (gemm.LOOPS) vs the same with
    # each call through dynamo's entry (compiling.STEADY) vs the same with each steady call through
    # AOT autograd's runtime wrapper (compiling.DIRECT) vs the same with the twin critics
    # stacked (sac_grads.MEMBERS) vs the same called from Python (inductor's Python wrapper where
    # it is C++) vs the compiled parts with adam_step between them vs the hand-written gradients
    # eagerly vs autograd, alternating rounds
    dnn, part = gemm.ONEDNN, sac_grads.WHOLE_UPDATE
    default = {"hand": True, "compiled": True, "whole": True, "onednn": dnn, "members": True, "cpp": True,
               "loops": True, "steady": True, "direct": True}
    forms = {"compiled": {}, "kernel": {"onednn": other_kernel()[1]}, "gemms": {"loops": False},
             "dynamo": {"steady": False},
             "wrapper": {"direct": False},
             "stacked": {"members": False}, "python": {"cpp": False}, "parts": {"whole": False},
             "hand": {"compiled": False}, "autograd": {"hand": False, "compiled": False}}

    def setting(change):
        f = {**default, **change}
        compiling.HAND_GRADS, agent.sac.compiled, compiling.WHOLE = f["hand"], f["compiled"], f["whole"]
        gemm.ONEDNN, sac_grads.MEMBERS, part.cpp_wrapper, gemm.LOOPS = f["onednn"], f["members"], f["cpp"], f["loops"]
        compiling.STEADY, compiling.DIRECT = f["steady"], f["direct"]

    try:
        timed = forms_in_rounds(forms, setting, update, rounds, 20)
    finally:
        setting({})
    for name, t in timed.items():
        out[name + "_s"], out[name + "_vs"] = t["s"], t["vs"]
    return out


def dense_vs_sb3(env_id: str, steps: int, warm: int, threads: int, rounds: int) -> dict:
    """``--method sac-dense``, Stable-Baselines3's SAC and SBX's (SB3 in JAX, its update jitted
    whole) in alternating rounds at ``threads`` threads: each round runs all three, so a slow
    patch of the machine slows each; the per-round ratios and their medians."""
    torch.set_num_threads(threads)
    ours, theirs, jax_sps, ours_pinned, jax_pinned = [], [], [], [], []
    cpus: dict[str, list[float]] = {"sac-dense": [], "sbx": []}
    cpu = min(os.sched_getaffinity(0)) if threads == 1 and hasattr(os, "sched_getaffinity") else None
    for _ in range(rounds):
        sps, busy = loop_rate(env_id, steps, warm, threads)
        ours.append(sps), cpus["sac-dense"].append(busy)
        theirs.append(bench_sb3(env_id, steps, warm))
        jax = sbx_rate(env_id, steps, warm, threads)
        jax_sps.append(None if jax is None else jax[0])
        if jax is not None:
            cpus["sbx"].append(jax[1])
        if theirs[-1] is None:
            return {"ours": float(np.median(ours)), "sb3": None, "sbx": None}
        if cpu is not None and jax_sps[-1] is not None:
            # one CPU each: with XLA's one-thread setting SBX still keeps more than one CPU busy
            allowed = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {cpu})
            try:
                ours_pinned.append(bench_loop(env_id, steps, warm, threads))
            finally:
                os.sched_setaffinity(0, allowed)
            jax_pinned.append(bench_sbx(env_id, steps, warm, threads, pin=cpu))
    out = {"ours": float(np.median(ours)), "sb3": float(np.median(theirs)), "sbx": None, "sbx_pinned": None}
    for key, mine, other in (("", ours, theirs), ("_sbx", ours, jax_sps), ("_pinned", ours_pinned, jax_pinned)):
        if not other or any(x is None for x in other):
            continue
        ratios = [a / b for a, b in zip(mine, other)]
        out.update({"ratio" + key: float(np.median(ratios)), "ratio_min" + key: min(ratios),
                    "ratio_max" + key: max(ratios)})
    if "ratio_sbx" in out:
        out["sbx"] = float(np.median(jax_sps))
    if "ratio_pinned" in out:
        out["ours_pinned"], out["sbx_pinned"] = float(np.median(ours_pinned)), float(np.median(jax_pinned))
    out["cpus"] = {k: float(np.median(v)) if v else None for k, v in cpus.items()}
    return out


SBX_RUN = """
import os, sys, time
if len(sys.argv) > 4:  # pinned to one CPU before JAX starts its threads
    os.sched_setaffinity(0, {int(sys.argv[4])})
import gymnasium as gym
from sbx import SAC
from stable_baselines3.common.callbacks import BaseCallback
env_id, steps, warm = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
import jax
print("jax devices:", jax.devices(), file=sys.stderr)
class Clock(BaseCallback):
    t0 = c0 = None
    def _on_step(self):
        if self.num_timesteps == warm + 5:
            self.t0, self.c0 = time.perf_counter(), time.process_time()
        return True
model = SAC("MlpPolicy", gym.make(env_id), batch_size=256, learning_starts=warm, train_freq=1, gradient_steps=1,
            policy_kwargs={"net_arch": [256, 256]}, buffer_size=100_000, seed=0, verbose=0)
clock = Clock()
model.learn(total_timesteps=warm + 5 + steps, callback=clock)
wall = time.perf_counter() - clock.t0
print(steps / wall, (time.process_time() - clock.c0) / wall)
"""


def bench_sbx(env_id: str, steps: int, warm: int, threads: int, device: str = "cpu",
              pin: int | None = None) -> float | None:
    """SBX's SAC with the SB3 run's settings, in a child process: XLA sizes its thread pool when
    JAX starts, so each thread count needs its own process (its start and the jit compile happen
    before the clock starts). ``pin``: a CPU the process is held to. Steps/s, or None when sbx-rl
    is not installed."""
    r = sbx_rate(env_id, steps, warm, threads, device, pin)
    return None if r is None else r[0]


def sbx_rate(env_id: str, steps: int, warm: int, threads: int, device: str = "cpu",
             pin: int | None = None) -> tuple[float, float] | None:
    """:func:`bench_sbx`'s (steps/s, CPUs its process kept busy over the timed steps)."""
    import importlib.util
    import subprocess
    import sys

    if importlib.util.find_spec("sbx") is None:
        return None
    env = _sbx_env(threads, device)
    cmd = [sys.executable, "-c", SBX_RUN, env_id, str(steps), str(warm)] + ([] if pin is None else [str(pin)])
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if r.returncode != 0:
        print(f"SBX failed: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}")
        return None
    sps, cpus = (float(x) for x in r.stdout.strip().splitlines()[-1].split())
    return sps, cpus


def _sbx_env(threads: int, device: str = "cpu") -> dict[str, str]:
    """XLA's settings for ``threads`` threads (its pool is sized when JAX starts)."""
    flags = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" if threads == 1 else ""
    return {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu" if device == "cpu" else "cuda",
            "OMP_NUM_THREADS": str(threads)}


def side_by_side(env_id: str, steps: int, warm: int) -> dict[str, list[float] | None]:
    """Two sweep trials at one thread each, as a sweep runs them (``cpus_per_trial = 1``): two
    processes started together, each timing its own loop after its warm-up (and compile), for
    ``--method sac-dense`` and for SBX. Steps/s of each process."""
    import importlib.util
    import subprocess
    import sys

    ours = [sys.executable, os.path.abspath(__file__), "--child", "sac-dense", "--env", env_id, "--steps", str(steps),
            "--warmup", str(warm)]
    runs = {"sac-dense": (ours, {**os.environ, "OMP_NUM_THREADS": "1"})}
    if importlib.util.find_spec("sbx") is not None:
        runs["sbx"] = ([sys.executable, "-c", SBX_RUN, env_id, str(steps), str(warm)], _sbx_env(1))
    out: dict[str, list[float] | None] = {"sbx": None}
    for name, (cmd, env) in runs.items():
        procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
                 for _ in range(2)]
        got = []
        for p in procs:
            stdout, stderr = p.communicate()
            if p.returncode != 0:
                print(f"{name} trial failed: {stderr.strip().splitlines()[-1] if stderr.strip() else p.returncode}")
                got = None
                break
            got.append(float(stdout.strip().splitlines()[-1].split()[0]))  # steps/s (SBX's child adds its CPUs)
        out[name] = got
    return out


def bench_sb3(env_id: str, steps: int, warm: int, device: str = "cpu") -> float | None:
    try:
        from stable_baselines3 import SAC
        from stable_baselines3.common.callbacks import BaseCallback
    except ImportError:
        return None
    import gymnasium as gym

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t0 = None

        def _on_step(self):
            if self.num_timesteps == warm + 5:
                self.t0 = time.perf_counter()
            return True

    model = SAC("MlpPolicy", gym.make(env_id), batch_size=256, learning_starts=warm, train_freq=1, gradient_steps=1,
                policy_kwargs={"net_arch": [256, 256]}, buffer_size=100_000, seed=0, device=device, verbose=0)
    clock = Clock()
    model.learn(total_timesteps=warm + 5 + steps, callback=clock)
    return steps / (time.perf_counter() - clock.t0)


def report_trials(t: dict) -> None:
    ours, sbx = t.get("sac-dense"), t.get("sbx")
    if ours:
        print(f"2 trials at 1 thread each, side by side: grd-viz --method sac-dense {ours[0]:.1f} + {ours[1]:.1f} = "
              f"{sum(ours):.1f} steps/s")
    if sbx:
        print(f"2 trials at 1 thread each, side by side: SBX SAC {sbx[0]:.1f} + {sbx[1]:.1f} = {sum(sbx):.1f} steps/s")
    if ours and sbx:
        print(f"ratio grd-viz / SBX, two trials side by side: {sum(ours) / sum(sbx):.2f}x")


def report_dense(dense: dict, rounds: int) -> None:
    for t, d in dense.items():
        if d["sb3"] is None:
            print(f"{t} thread(s): stable-baselines3 not installed (pip install -e '.[bench]'): no side-by-side")
            continue
        print(f"{t} thread(s): grd-viz --method sac-dense {d['ours']:7.1f} steps/s, "
              f"SB3 SAC {d['sb3']:7.1f} steps/s "
              f"(medians of {rounds} alternating rounds): {d['ratio']:.2f}x, rounds "
              f"{d['ratio_min']:.2f}-{d['ratio_max']:.2f} (target >= 3x)")
        if d["sbx"] is None:
            print(f"{t} thread(s): SBX not installed (pip install -e '.[bench]'): no JAX peer")
            continue
        print(f"{t} thread(s): grd-viz --method sac-dense {d['ours']:7.1f} steps/s, SBX SAC {d['sbx']:7.1f} "
              f"steps/s (medians of {rounds} alternating rounds): {d['ratio_sbx']:.2f}x, rounds "
              f"{d['ratio_min_sbx']:.2f}-{d['ratio_max_sbx']:.2f} (target >= {1.2 if t == 1 else 1.5}x)")
        cpus = d["cpus"]
        if cpus["sac-dense"] is not None and cpus["sbx"] is not None:
            print(f"{t} thread(s): CPUs kept busy over the timed steps (process CPU time / wall time, medians): "
                  f"grd-viz --method sac-dense {cpus['sac-dense']:.2f}, SBX SAC {cpus['sbx']:.2f}")
        if d["sbx_pinned"] is not None:
            print(f"{t} thread(s), each held to one CPU: grd-viz --method sac-dense {d['ours_pinned']:7.1f} "
                  f"steps/s, SBX SAC {d['sbx_pinned']:7.1f} steps/s: {d['ratio_pinned']:.2f}x, rounds "
                  f"{d['ratio_min_pinned']:.2f}-{d['ratio_max_pinned']:.2f} (target >= 1.2x)")


def report_floor(g: dict, threads: int) -> None:
    f = g["forms"]
    ms = lambda k: f"{f[k]['s'] * 1e3:.2f}"  # noqa: E731
    vs = lambda k: f"{f[k]['vs']:.2f}x (rounds {f[k]['vs_min']:.2f}-{f[k]['vs_max']:.2f})"  # noqa: E731
    print(f"[{threads} thread(s)] full GRD update (rounds in alternating order; each ratio the median of the "
          f"round-by-round ratios to one compiled program): one compiled program, called steady, {ms('compiled')} ms; "
          f"its compiled parts with adam_step between them {ms('parts')} ms, {vs('parts')}; autograd with the fast "
          f"layers (--no-compile) {ms('autograd')} ms, {vs('autograd')}; autograd with the plain layers "
          f"{ms('reference')} ms, {vs('reference')}")
    print(f"[{threads} thread(s)] full GRD update, the same program with {other_kernel()[0]}: "
          f"{ms('kernel')} ms, {vs('kernel')}; with a GEMM call for each small product it writes as a loop: "
          f"{ms('gemms')} ms, {vs('gemms')}; with each call of its programs through dynamo's entry: "
          f"{ms('dynamo')} ms, {vs('dynamo')}; with each steady call through AOT autograd's runtime wrapper: "
          f"{ms('wrapper')} ms, {vs('wrapper')}")
    for name, key, fl in (("GRD full update", "full", g["flops"]),
                          ("generative model step", "model", g["model_flops"])):
        m = g[key]
        print(f"[{threads} thread(s)] {name + ':':25s} {fl / 1e9:6.3f} GFLOP (fwd + bwd), "
              f"{m['update_s'] * 1e3:6.2f} ms, "
              f"GEMM rate {m['rate'] / 1e9:5.1f} GFLOP/s -> floor {fl / m['rate'] * 1e3:5.2f} ms, "
              f"ratio to floor {m['ratio']:.2f}x (rounds {m['ratio_min']:.2f}-{m['ratio_max']:.2f}; target <= 1.4x)")
    q = g["parts"]
    step = q["act"] + q["env_store"] + q["update"]
    floor_s = g["flops"] / g["full"]["rate"]
    print(f"[{threads} thread(s)] GRD loop, per step (medians): act {q['act'] * 1e3:.2f} ms, "
          f"env step + store {q['env_store'] * 1e3:.2f} ms, "
          f"update {q['update'] * 1e3:.2f} ms (sampling inside); the loop at {g['sps']:.1f} steps/s is "
          f"{g['sps'] * floor_s:.2f}x its update floor's rate (target >= 0.8x); the update is "
          f"{q['update'] / step:.0%} of a step")
    p = g["paired"]
    print(f"[{threads} thread(s)] GRD full update, paired:   median {p['update_s'] * 1e3:6.2f} ms, "
          f"ratio to floor {p['ratio']:.2f}x "
          f"(quartiles {p['q1']:.2f}-{p['q3']:.2f}) over {p['pairs']} updates, each right after its own "
          f"GEMM-rate sample (target <= 1.4x)")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="HalfCheetah-v5")
    p.add_argument("--steps", type=int, default=300, help="timed steps per measurement")
    p.add_argument("--warmup", type=int, default=5000, help="random steps in the buffer before timing")
    p.add_argument("--rounds", type=int, default=12, help="alternating GEMM-rate / update rounds for the floor")
    p.add_argument("--sb3-rounds", type=int, default=5, help="alternating sac-dense / SB3 rounds per thread count")
    p.add_argument("--only-floor", action="store_true", help="only the GRD update against its floor")
    p.add_argument("--only-trials", action="store_true", help="only the two one-thread trials side by side")
    p.add_argument("--only-peers", action="store_true",
                   help="only sac-dense against SB3 and SBX in alternating rounds, at 1 and 2 threads")
    p.add_argument("--child", choices=["sac-dense"], help=argparse.SUPPRESS)  # one trial of side_by_side
    args = p.parse_args()
    if args.child:
        print(bench_loop(args.env, max(args.steps, 1000), args.warmup, 1))
        return
    if args.only_trials:
        report_trials(side_by_side(args.env, max(args.steps, 1000), args.warmup))
        return
    if args.only_peers:
        n = torch.get_num_threads()
        report_dense({t: dense_vs_sb3(args.env, max(args.steps, 1000), args.warmup, t, args.sb3_rounds)
                      for t in sorted({1, n})}, args.sb3_rounds)
        return

    n_threads = torch.get_num_threads()
    thread_counts = sorted({1, n_threads})
    print(f"torch {torch.__version__}, threads {thread_counts}, env {args.env}")
    grds, sacs = {}, {}
    for t in thread_counts:
        torch.set_num_threads(t)
        print(f"[{t} thread(s)] 1024^3 GEMM rate: the updates' kernel (grd_viz.fast.gemm, oneDNN "
              f"{'on' if gemm.ONEDNN else 'off'}) {matmul_rate() / 1e9:.0f} GFLOP/s, MKL's (torch.mm) "
              f"{matmul_rate(mm=torch.mm) / 1e9:.0f} GFLOP/s; the floors below take the updates' kernel")
        grds[t] = bench_grd(args.env, args.steps, args.warmup, args.rounds)
        report_floor(grds[t], t)
    if args.only_floor:
        return
    for t in thread_counts:
        torch.set_num_threads(t)
        sacs[t] = sac_floor(args.env, args.warmup, max(3, args.rounds // 2))
    dense = {t: dense_vs_sb3(args.env, max(args.steps, 1000), args.warmup, t, args.sb3_rounds)
             for t in thread_counts}
    torch.set_num_threads(n_threads)
    g = grds[n_threads]
    sb3 = dense[n_threads]["sb3"]
    print(f"grd-viz GRD, 1 update/step:           {g['sps']:8.1f} steps/s")
    print(f"grd-viz SAC part alone, 1 update/step:{g['sac_sps']:8.1f} steps/s")
    if sb3 is None:
        print("stable-baselines3 not installed (pip install -e '.[bench]'): no side-by-side")
    else:
        print(f"Stable-Baselines3 SAC, 1 update/step: {sb3:8.1f} steps/s")
        print(f"ratio grd-viz SAC / SB3 SAC:          {g['sac_sps'] / sb3:8.2f}x")
        report_dense(dense, args.sb3_rounds)
        print(f"ratio grd-viz GRD (full) / SB3 SAC:   {g['sps'] / sb3:8.2f}x")
    for t, sac in sacs.items():
        print(f"[{t} thread(s)] SAC update alone: {sac['flops'] / 1e9:.3f} GFLOP, "
              f"{sac['update_s'] * 1e3:.2f} ms; "
              f"floor {sac['flops'] / sac['rate'] * 1e3:.2f} ms at the 1024^3 GEMM rate of the updates' kernel "
              f"({sac['rate'] / 1e9:.0f} GFLOP/s; {sac['ratio']:.2f}x, rounds "
              f"{sac['ratio_min']:.2f}-{sac['ratio_max']:.2f}; target <= 1.5x), "
              f"{sac['flops'] / sac['rate_small'] * 1e3:.2f} ms at the rate of a 256^3 GEMM "
              f"({sac['rate_small'] / 1e9:.0f} GFLOP/s); MKL's 1024^3 rate {sac['rate_mkl'] / 1e9:.0f} GFLOP/s "
              f"(floor {sac['flops'] / sac['rate_mkl'] * 1e3:.2f} ms)")
        forms = ((f"the same with {other_kernel()[0]}", "kernel"), ("with a GEMM for each small product", "gemms"),
                 ("with each call through dynamo's entry", "dynamo"),
                 ("with each steady call through AOT autograd's runtime wrapper", "wrapper"),
                 ("with the twin critics stacked", "stacked"), ("called from Python", "python"),
                 ("compiled parts with adam_step", "parts"), ("hand-written eagerly", "hand"), ("autograd", "autograd"))
        print(f"[{t} thread(s)] SAC update (rounds in alternating order; each ratio the median of the round-by-round "
              f"ratios to one compiled program): one compiled program, called steady, "
              f"{sac['compiled_s'] * 1e3:.2f} ms; "
              + "; ".join(f"{label} {sac[k + '_s'] * 1e3:.2f} ms, {sac[k + '_vs']:.2f}x" for label, k in forms))
    report_trials(side_by_side(args.env, max(args.steps, 1000), args.warmup))


if __name__ == "__main__":
    main()
