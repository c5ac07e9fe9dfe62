"""Algorithm 1 of the paper, top to bottom: collect, update the generative model and SAC, evaluate,
checkpoint. ``train(cfg)`` is the whole of ``grd-viz train``; :mod:`grd_viz.store.runfolder` says what
its folder holds and how no run is lost.

Resume: ``train(cfg, resume="run/checkpoint.pt")`` restores the models, optimizers, counters,
RNG states, the evaluation history and the replay buffer of the checkpoint's step, and then
continues from there. What it does not restore is the env itself: it starts a fresh episode
(seeded by the episode count). So a checkpoint written at an episode boundary resumes exactly as
the run would have gone on; one written mid-episode (Ctrl-C, or a ``--checkpoint-every`` that is
not a multiple of the episode length) drops the unfinished episode from the episode table (its
steps stay in the buffer as transitions), and the episodes and evaluations after it differ from
those of an uninterrupted run.
"""

from __future__ import annotations

import errno
import json
import math
import os
import signal
import sys
import time
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from grd_viz.config import TrainConfig
from grd_viz.envs.make import check_spaces, describe, make_env, probe_env
from grd_viz.errors import GrdVizError
from grd_viz.fast.perf import keep_freed_memory
from grd_viz.learn.agent import Agent
from grd_viz.learn.buffer import ReplayBuffer
from grd_viz.learn.cores import CoreShare
from grd_viz.learn.evaluation import evaluate, rounded
from grd_viz.store import runfolder
from grd_viz.store.atomic import write_atomic
from grd_viz.store.checkpoint import (History, load_checkpoint, make_payload, payload_bytes, policy_mask_used,
                                      save_atomic)
from grd_viz.store.metrics import read_metrics_file

EVAL_SEED_OFFSET = 1_000_003  # eval episodes use their own seeds, the same at every evaluation


class Interrupted(Exception):
    """Raised by train() after Ctrl-C / SIGTERM, once the final checkpoint is written."""

    def __init__(self, path: Path, step: int):
        super().__init__(f"interrupted at step {step}; checkpoint written to {path}")
        self.path, self.step = path, step


class MetricsLog:
    """metrics.jsonl: appended line by line, each line whole or not at all (a write the disk cuts
    short is taken back). On resume the lines up to the checkpoint's step are kept (from
    ``source``, the resumed run's file) and later ones, and unreadable ones, are cut."""

    def __init__(self, path: Path, keep_until: int | None = None, source: Path | None = None,
                 last_step: int | None = None):
        self.path, self.last_step = path, last_step
        source = source or path
        if keep_until is not None and source.exists():
            kept = [json.dumps(r) for r in read_metrics_file(source).records if r["step"] <= keep_until]
            write_atomic(path, "".join(l + "\n" for l in kept).encode())  # a kill here keeps the old lines
        else:
            path.write_text("")
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND)

    def write(self, record: dict[str, Any]) -> None:
        clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in record.items()}
        line = (json.dumps(clean) + "\n").encode()
        end = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            if os.write(self._fd, line) != len(line):
                raise OSError(errno.ENOSPC, "No space left on device")
        except OSError as e:
            try:
                os.ftruncate(self._fd, end)  # no half line
            except OSError:
                pass
            raise runfolder.write_failed(self.path.parent, e, self.path.name, len(line), self.last_step) from None

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class _StopRequest:
    """Ctrl-C (SIGINT), SIGTERM and SIGHUP ask the training loop to stop at the end of the current step,
    which then writes the checkpoint of a whole step. The handler raises nothing the first time:
    a KeyboardInterrupt raised wherever the main thread happens to be can land in code that
    swallows it (a finaliser, a library's broad except), and the run would go on as if the signal
    never came. A second signal raises at once."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print("grd-viz: stopping after this step (Ctrl-C again to stop at once)", file=sys.stderr, flush=True)


@contextmanager
def _graceful_stop():
    """Install a :class:`_StopRequest` for SIGINT, SIGTERM and SIGHUP while training (main thread only:
    elsewhere the signals keep their handlers and ``stop.requested`` stays False)."""
    stop = _StopRequest()
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        try:
            old[sig] = signal.signal(sig, stop)
        except ValueError:  # not the main thread
            break
    try:
        yield stop
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def _seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)


def check_resources(cfg: TrainConfig, obs_dim: int, act_dim: int) -> None:
    """Refuse, before any work, what this machine cannot run: more threads than it has cores, a
    replay buffer larger than its memory."""
    cores = os.cpu_count() or 1
    if cfg.threads > cores:
        raise GrdVizError(f"--threads {cfg.threads} is more than this machine's {cores} cores: pass --threads "
                          f"{cores} or fewer (0: torch's default)")
    need = ReplayBuffer.bytes_for(cfg.buffer_size, obs_dim, act_dim)
    have = _memory_bytes()
    if have and need > 0.8 * have:
        raise GrdVizError(f"--buffer-size {cfg.buffer_size} needs {need / 2**30:.1f} GiB for this env's "
                          f"{obs_dim} + {act_dim} dims, more than this machine's {have / 2**30:.1f} GiB allow: "
                          f"pass a smaller --buffer-size")


def _memory_bytes() -> int:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return 0


def train(cfg: TrainConfig, resume: str | Path | None = None,
          on_event: Callable[[str, dict[str, Any]], None] | None = None, overwrite: bool = False) -> Path:
    """Run Algorithm 1 for ``cfg.steps`` environment steps; returns the checkpoint's path.

    ``on_event(kind, record)`` is called with every metrics record ("train", "eval", "episode").
    A run folder that holds a run is refused unless this is its ``resume`` or ``overwrite`` is
    given; a folder another run trains in is refused (see :mod:`grd_viz.store.runfolder`).
    """
    keep_freed_memory()
    ckpt = load_checkpoint(resume) if resume is not None else None
    env = make_env(cfg.env, cfg.env_kwargs, cfg.max_episode_steps)
    eval_env = make_env(cfg.env, cfg.env_kwargs, cfg.max_episode_steps)
    spec = describe(env, cfg.env, cfg.env_kwargs)
    try:
        probe_env(eval_env, cfg.env, cfg.env_kwargs)  # an env that cannot step fails here, nothing written
        if ckpt is not None:
            check_spaces(env, ckpt.env.obs_dim, ckpt.env.act_dim, ckpt.env.id, str(resume))
            if ckpt.step >= cfg.steps:
                raise GrdVizError(f"{resume} is already at step {ckpt.step} of --steps {cfg.steps}: "
                                  f"pass a larger --steps to train further")
        check_resources(cfg, spec.obs_dim, spec.act_dim)
        run_dir = runfolder.prepare(cfg.run_dir())
        lock = runfolder.RunLock(run_dir).acquire()
    except BaseException:
        env.close(), eval_env.close()
        raise
    share = CoreShare(cfg.threads)
    try:
        return _train(cfg, ckpt, env, eval_env, spec, run_dir, on_event, overwrite, share)
    finally:
        share.leave()
        lock.release()
        env.close()
        eval_env.close()


def _train(cfg, ckpt, env, eval_env, spec, run_dir: Path, on_event, overwrite: bool, share: CoreShare) -> Path:
    resumed_here = ckpt is not None and run_dir.resolve() == ckpt.path.parent.resolve()
    if runfolder.holds_run(run_dir) and not resumed_here:
        if not overwrite:
            raise GrdVizError(f"{run_dir} holds a run already: continue it with --resume "
                              f"{run_dir / runfolder.CHECKPOINT}, replace it with --overwrite, or pass another --out")
        runfolder.clear_run(run_dir)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    share.join()  # --threads 0: this run's share of the cores, while other runs train beside it
    _seed_everything(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    agent = Agent(cfg, spec)
    top_k = agent.redistributor.top_episodes  # IRCR keeps its best episodes
    buffer = ReplayBuffer(cfg.buffer_size, spec.obs_dim, spec.act_dim, top_k)  # lazily mapped
    history = History()
    step = episodes = updates = 0
    update_credit = 0.0
    best_return = -math.inf
    ckpt_path = run_dir / runfolder.CHECKPOINT

    if ckpt is not None:
        agent.load_state(ckpt.data["models"], ckpt.data["optimizers"])
        c = ckpt.data["counters"]
        step, episodes, updates, update_credit = c["step"], c["episodes"], c["updates"], c["update_credit"]
        history = History.from_payload(ckpt.history)
        best_return = ckpt.data["eval"]["best_return"]
        if best_return is None:
            best_return = -math.inf
        torch.set_rng_state(ckpt.data["rng"]["torch"])
        rng.bit_generator.state = ckpt.data["rng"]["numpy"]
        resumed_buffer = False
        bpath = runfolder.buffer_for(ckpt.path.parent, step)
        if bpath is not None:
            try:
                resumed_buffer = buffer.load(bpath) == step
            except (ValueError, KeyError, OSError, EOFError, zipfile.BadZipFile):
                resumed_buffer = False
        if not resumed_buffer:  # documented choice: refill, with random actions, before updating again
            buffer = ReplayBuffer(buffer.capacity, spec.obs_dim, spec.act_dim, top_k)
            buffer.n_episodes = episodes
            print(f"grd-viz: no replay buffer of step {step} beside {ckpt.path}; refilling it with "
                  f"{cfg.warmup_steps} steps of random actions before updating again", file=sys.stderr)
    metrics = MetricsLog(run_dir / runfolder.METRICS, keep_until=step if ckpt is not None else None,
                         source=ckpt.path.parent / runfolder.METRICS if ckpt is not None else None,
                         last_step=ckpt.step if ckpt is not None and resumed_here else None)
    refill_until = step + cfg.warmup_steps if ckpt is not None and buffer.size == 0 else cfg.warmup_steps

    def emit(kind: str, record: dict[str, Any], extra: dict[str, Any] | None = None) -> None:
        """A metrics.jsonl line; ``on_event`` also gets ``extra`` (live objects, not written)."""
        record = {"kind": kind, "step": step, "time": round(time.time(), 3), **record}
        metrics.write(record)
        if on_event is not None:
            on_event(kind, {**record, **(extra or {})})

    saved = {"step": ckpt.step if ckpt is not None and resumed_here else None}  # the last whole checkpoint here

    def write_checkpoint() -> None:
        """Buffer first, under its step's name; then the checkpoint; then the older buffers go
        (a kill between any two leaves a checkpoint with its own buffer beside it). A disk that
        cannot hold them is found before a byte is written; a write that fails midway leaves no
        part of itself (a buffer without its checkpoint is removed) and one line saying so."""
        counters = {"step": step, "episodes": episodes, "updates": updates, "update_credit": update_credit}
        payload = make_payload(cfg, spec, agent, counters, history, best_return, rng)
        need = payload_bytes(payload) + (buffer.saved_bytes() if cfg.save_buffer else 0)
        what = f"the checkpoint of step {step}"
        runfolder.check_space(run_dir, need, what, saved["step"])
        bpath = runfolder.buffer_path(run_dir, step)
        try:
            if cfg.save_buffer:
                buffer.save(bpath, step)
            save_atomic(payload, ckpt_path)
        except (OSError, RuntimeError) as e:  # torch.save reports a full disk as a RuntimeError
            if saved["step"] != step:
                bpath.unlink(missing_ok=True)
            raise runfolder.write_failed(run_dir, e, what, need, saved["step"]) from None
        saved["step"] = metrics.last_step = step
        runfolder.prune_buffers(run_dir, keep=step if cfg.save_buffer else None)

    def reset_env():
        return env.reset(seed=cfg.seed * 7919 + episodes)[0]

    from tqdm import tqdm

    bar = tqdm(total=cfg.steps, initial=step, disable=not cfg.progress, unit="step", dynamic_ncols=True,
               desc=f"{cfg.method} {cfg.env}")
    sums: dict[str, torch.Tensor] = {}
    n_sum = 0
    t_log, s_log = time.perf_counter(), step
    obs = reset_env()
    if on_event is not None:  # not a metrics line: what a live viewer needs to lay itself out
        on_event("start", {"kind": "start", "step": step, "spec": spec, "config": cfg, "run_dir": str(run_dir),
                           "resumed": ckpt is not None, "agent": agent, "buffer": buffer})
    last_eval = history.eval_return[-1] if history.eval_return else None
    # the progress bar's postfix: the collected episodes' return (what SB3 and CleanRL show), the
    # last evaluation's, and the model's two losses under their names
    post = {"ep_return": "-", "eval": "-" if last_eval is None else f"{last_eval:.1f}"}
    recent: list[float] = []  # the last 10 episodes' returns
    if cfg.eval_episodes > 0 and cfg.steps < cfg.eval_every and step < cfg.steps:
        print(f"grd-viz: --steps {cfg.steps} is below --eval-every {cfg.eval_every}: the run evaluates once, "
              f"at its last step", file=sys.stderr)
    updates_here = 0  # updates in this process (the first one compiles)
    try:
        with _graceful_stop() as stop:
            while step < cfg.steps:
                # ---- collect one step (uniform random during warm-up / refill)
                if step < refill_until:
                    low, high = np.asarray(spec.action_low), np.asarray(spec.action_high)
                    action = rng.uniform(low, high).astype(np.float32)
                else:
                    action = agent.act(obs)
                next_obs, delayed, term, trunc, info = env.step(action)
                buffer.add(obs, action, next_obs, term, info["dense_reward"])
                step += 1
                if term or trunc:
                    buffer.end_episode(delayed)  # the learner sees R only here
                    episodes += 1
                    emit("episode", {"return": float(delayed), "length": int(info["episode_length"])})
                    recent = [*recent[-9:], float(delayed)]
                    post["ep_return"] = f"{np.mean(recent):.1f}"
                    obs = reset_env()
                else:
                    obs = next_obs

                # ---- update the generative model, then SAC on its reward (Alg. 1 inner loop)
                if step >= refill_until and buffer.n_complete > 0:
                    update_credit += cfg.updates_per_step
                    while update_credit >= 1.0:
                        update_credit -= 1.0
                        if updates_here == 0 and cfg.compile and cfg.progress:
                            bar.write("grd-viz: compiling the updates (torch.compile, 10-30 s once; --no-compile skips it)")
                        m = agent.update(buffer, rng)
                        updates_here += 1
                        updates += 1
                        for k, v in m.items():
                            sums[k] = sums[k] + v if k in sums else v.clone()
                        n_sum += 1

                # ---- log, evaluate, checkpoint
                if step % cfg.log_every == 0:
                    now = time.perf_counter()
                    sps = (step - s_log) / max(now - t_log, 1e-9)
                    t_log, s_log = now, step
                    rec = {k: float(v) / n_sum for k, v in sums.items()} if n_sum else {}
                    rec.update({"sps": sps, "updates": updates, "episodes": episodes})
                    masks = agent.redistributor.masks()
                    if masks is not None:
                        rec.update({f"kept/{k}": int(v.sum()) for k, v in masks["greedy"].items()})
                    emit("train", rec)
                    sums, n_sum = {}, 0
                    # tqdm shows the speed itself; the postfix stays short enough for 80 columns
                    post.update({name: f"{rec[k]:.2g}" for k, name in (("loss/rew", "L_rew"), ("loss/dyn", "L_dyn"))
                                 if k in rec})
                    bar.set_postfix(post, refresh=False)
                if (step % cfg.eval_every == 0 or step == cfg.steps) and cfg.eval_episodes > 0 and \
                        (not history.step or history.step[-1] != step):  # and always at the last step
                    ev = evaluate(agent, eval_env, cfg.eval_episodes, cfg.seed + EVAL_SEED_OFFSET)
                    masks = agent.redistributor.masks()
                    if masks is not None:
                        masks["compact"] = policy_mask_used(agent, spec.obs_dim)
                    history.append(step, ev, masks)
                    last_eval = ev["eval_return"]
                    best_return = max(best_return, last_eval)
                    if masks is not None:
                        ev["p_edge"] = {k: rounded(masks["probs"][k]) for k in ("s2r", "a2r")}
                        ev["kept"] = {k: int(v.sum()) for k, v in masks["greedy"].items()}
                    emit("eval", ev, {"masks": masks, "agent": agent})
                    post["eval"] = f"{last_eval:.1f}"  # the eval of this step, not of the one before
                    bar.set_postfix(post, refresh=False)
                if step % cfg.checkpoint_every == 0 or step == cfg.steps:
                    write_checkpoint()
                bar.update(1)
                share.poll()
                if stop.requested:
                    raise KeyboardInterrupt
    except KeyboardInterrupt:
        bar.close()
        write_checkpoint()
        metrics.close()
        if on_event is not None:
            on_event("end", {"kind": "end", "step": step, "interrupted": True})
        raise Interrupted(ckpt_path, step) from None
    finally:
        bar.close()
        metrics.close()
    if on_event is not None:
        on_event("end", {"kind": "end", "step": step, "interrupted": False})
    return ckpt_path
