"""Algorithm 1 of the paper, top to bottom: collect, update the generative model and SAC, evaluate,
checkpoint. ``train(cfg)`` is the whole of ``grd-viz train``; :mod:`grd_viz.store.runfolder` says what
its folder holds and how no run is lost.

Resume: ``train(cfg, resume=ckpt)`` (a loaded checkpoint, or its path) restores the models, optimizers, counters,
RNG states, the evaluation history and the replay buffer of the checkpoint's step, and then
continues from there. What it does not restore is the env itself: it starts a fresh episode
(seeded by the episode count). So a checkpoint written at an episode boundary resumes exactly as
the run would have gone on; one written mid-episode (Ctrl-C, or a ``--checkpoint-every`` that is
not a multiple of the episode length) drops the unfinished episode from the episode table (its
steps stay in the buffer as transitions), and the episodes and evaluations after it differ from
those of an uninterrupted run.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
import zipfile
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch

from grd_viz.config import TrainConfig, task_name
from grd_viz.envs.make import check_spaces, describe, make_env, probe_env
from grd_viz.errors import GrdVizError
from grd_viz.fast.perf import keep_freed_memory
from grd_viz.learn import devices, evidence
from grd_viz.learn.agent import Agent
from grd_viz.learn.buffer import ReplayBuffer
from grd_viz.learn.cores import CoreShare
from grd_viz.learn.edges import reward_edges
from grd_viz.learn.evaluation import evaluate, rounded
from grd_viz.learn.runstate import Checkpoint, Counters, History, capture, load_checkpoint, masks_of
from grd_viz.process import signal_handlers
from grd_viz.store import runfolder
from grd_viz.store.checkpoint import payload_bytes, save_atomic
from grd_viz.store.metrics import MetricsLog

EVAL_SEED_OFFSET = 1_000_003  # eval episodes use their own seeds, the same at every evaluation
FOLD_EVERY = 64
"""Updates whose metrics are kept before they are summed (``_Run.add_metrics``)."""


class Interrupted(Exception):
    """Raised by train() after Ctrl-C / SIGTERM, once the final checkpoint is written."""

    def __init__(self, path: Path, step: int):
        super().__init__(f"interrupted at step {step}; checkpoint written to {path}")
        self.path, self.step = path, step


class _StopRequest:
    """Ctrl-C (SIGINT), SIGTERM and SIGHUP ask the training loop to stop at the end of the current step,
    which then writes the checkpoint of a whole step. The handler raises nothing the first time:
    a KeyboardInterrupt raised wherever the main thread happens to be can land in code that
    swallows it (a finaliser, a library's broad except), and the run would go on as if the signal
    never came. A second Ctrl-C raises at once; a second SIGTERM or SIGHUP does not (a process
    manager, or a parent's death told twice, repeats them: the stop is already on its way)."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum, frame) -> None:
        if self.requested:
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            return
        self.requested = True
        print("grd-viz: stopping after this step (Ctrl-C again to stop at once)", file=sys.stderr, flush=True)


def _termination_deferred():
    """While the last checkpoint is written: SIGTERM and SIGHUP are ignored (a second one would cut
    the write short and lose the steps since the previous checkpoint); Ctrl-C still stops at once."""
    return signal_handlers((signal.SIGTERM, signal.SIGHUP), signal.SIG_IGN)


@contextmanager
def _graceful_stop():
    """Install a :class:`_StopRequest` for SIGINT, SIGTERM and SIGHUP while training (main thread only:
    elsewhere the signals keep their handlers and ``stop.requested`` stays False)."""
    stop = _StopRequest()
    with signal_handlers((signal.SIGINT, signal.SIGTERM, signal.SIGHUP), stop):
        yield stop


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


def train(cfg: TrainConfig, resume: Checkpoint | str | Path | None = None,
          on_event: Callable[[str, dict[str, Any]], None] | None = None, overwrite: bool = False) -> Path:
    """Run Algorithm 1 for ``cfg.steps`` environment steps; returns the checkpoint's path.
    ``resume``: the checkpoint to go on from (as its caller loaded it, or its path).

    ``on_event(kind, record)`` is called with every metrics record ("train", "eval", "episode").
    A run folder that holds a run is refused unless this is its ``resume`` or ``overwrite`` is
    given; a folder another run trains in is refused (see :mod:`grd_viz.store.runfolder`).
    """
    keep_freed_memory()
    ckpt = load_checkpoint(resume) if isinstance(resume, (str, Path)) else resume
    env = make_env(cfg.env, cfg.env_kwargs, cfg.max_episode_steps)
    eval_env = make_env(cfg.env, cfg.env_kwargs, cfg.max_episode_steps)
    spec = describe(env, cfg.env, cfg.env_kwargs)
    try:
        probe_env(eval_env, cfg.env, cfg.env_kwargs)  # an env that cannot step fails here, nothing written
        if ckpt is not None:
            check_spaces(env, ckpt.env.obs_dim, ckpt.env.act_dim, ckpt.env.id, str(ckpt.path))
            if ckpt.step >= cfg.steps:
                raise GrdVizError(f"{ckpt.path} is already at step {ckpt.step} of --steps {cfg.steps}: "
                                  f"pass a larger --steps to train further")
        check_resources(cfg, spec.obs_dim, spec.act_dim)
        device = devices.resolve(cfg.device)
        run_dir = runfolder.prepare(cfg.run_dir())
        lock = runfolder.RunLock(run_dir).acquire()
    except BaseException:
        env.close(), eval_env.close()
        raise
    share = CoreShare(cfg.threads)
    try:
        return _train(cfg, ckpt, env, eval_env, spec, run_dir, on_event, overwrite, share, device)
    finally:
        share.leave()
        lock.release()
        env.close()
        eval_env.close()


def _train(cfg, ckpt, env, eval_env, spec, run_dir: Path, on_event, overwrite: bool, share: CoreShare,
           device: torch.device) -> Path:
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
    run = _Run(cfg, spec, env, eval_env, run_dir, on_event, device)
    if ckpt is not None:
        run.resume(ckpt, resumed_here)
    run.open_metrics(ckpt, resumed_here)
    return run.loop(share)


class _Run:
    """One training run's live state and its parts, called in order by :meth:`loop`."""

    def __init__(self, cfg: TrainConfig, spec, env, eval_env, run_dir: Path, on_event, device: torch.device):
        self.cfg, self.spec, self.env, self.eval_env = cfg, spec, env, eval_env
        self.run_dir, self.on_event = run_dir, on_event
        self.rng = np.random.default_rng(cfg.seed)
        self.agent = Agent(cfg, spec, device, compiled_acting=True)
        # IRCR keeps its best episodes; the arrays map lazily: untouched capacity costs no memory
        self.buffer = ReplayBuffer(cfg.buffer_size, spec.obs_dim, spec.act_dim, self.agent.redistributor.top_episodes)
        self.counters, self.history, self.best_return = Counters(), History(), -math.inf
        self.evidence = None  # the last evidence of the reward edges (grd_viz.learn.evidence)
        self.saved_step: int | None = None  # the last whole checkpoint in this folder
        self.refill_until = cfg.warmup_steps  # random actions, no updates, until this step
        self.ckpt_path = run_dir / runfolder.CHECKPOINT
        self.sums: dict[str, torch.Tensor] = {}  # the update metrics of the current log interval
        self.pending: list[dict[str, torch.Tensor]] = []  # those not yet in the sums (add_metrics)
        self.n_sum = 0
        self.updates_here = 0  # updates in this process (the first one compiles)
        self.recent: list[float] = []  # the last 10 episodes' returns, for the progress bar

    # ------------------------------------------------------------------ the loop
    def loop(self, share: CoreShare) -> Path:
        """Algorithm 1: collect a step, update the generative model and SAC on its reward, and
        log, evaluate and checkpoint on their intervals, until ``cfg.steps`` or a stop signal."""
        cfg, c = self.cfg, self.counters
        self.start_bar()
        obs = self.reset_env()
        self.event("start", {"spec": self.spec, "config": cfg, "run_dir": str(self.run_dir),
                             "resumed": c.step > 0, "agent": self.agent, "buffer": self.buffer}, write=False)
        try:
            with _graceful_stop() as stop:
                while c.step < cfg.steps:
                    obs = self.collect(obs)
                    if c.step >= self.refill_until and self.buffer.n_complete > 0:
                        self.update()
                    if c.step % cfg.log_every == 0:
                        self.log()
                    if self.eval_due():
                        self.evaluate()
                    if c.step % cfg.checkpoint_every == 0 or c.step == cfg.steps:
                        self.write_checkpoint()
                    self.bar.update(1)
                    share.poll()
                    if stop.requested:
                        raise KeyboardInterrupt
        except KeyboardInterrupt:
            self.bar.close()
            with _termination_deferred():
                self.write_checkpoint()
            self.event("end", {"interrupted": True}, write=False)
            raise Interrupted(self.ckpt_path, c.step) from None
        finally:
            self.bar.close()
            self.metrics.close()
        self.event("end", {"interrupted": False, **self.outcome()}, write=False)
        return self.ckpt_path

    def outcome(self) -> dict[str, Any]:
        """The run as it ended: its evaluations, last and best return, corr(r~, r) of the last one,
        and the reward parents its masks keep (None for a method without masks)."""
        h, masks = self.history, self.agent.redistributor.masks()
        parents = None
        if masks is not None:
            edges = reward_edges(self.spec.obs_labels, self.spec.act_labels, masks["probs"], masks["greedy"], None)
            parents = [e.label for e in edges if e.kept]
        return {"evaluations": len(h), "last_return": float(h.eval_return[-1]) if len(h) else None,
                "best_return": self.best_return if len(h) else None,
                "corr": float(h.reward_corr[-1]) if len(h) else None, "parents": parents}

    # ------------------------------------------------------------------ its parts
    def resume(self, ckpt, resumed_here: bool) -> None:
        """The checkpoint's models, optimizers, counters, history, generators and, if its step's
        buffer is beside it, the buffer; else the buffer refills with random steps first."""
        self.counters, self.history, self.best_return = ckpt.restore(self.agent, self.rng)
        self.evidence = ckpt.evidence
        if self.cfg.reward_edges == "evidence" and ckpt.evidence is not None:
            self.agent.use_evidence(ckpt.evidence)
        self.saved_step = ckpt.step if resumed_here else None
        step = self.counters.step
        bpath = runfolder.buffer_for(ckpt.path.parent, step)
        try:
            resumed_buffer = bpath is not None and self.buffer.load(bpath) == step
        except (ValueError, KeyError, OSError, EOFError, zipfile.BadZipFile):
            resumed_buffer = False
        if not resumed_buffer:  # documented choice: refill, with random actions, before updating again
            self.buffer = ReplayBuffer(self.buffer.capacity, self.spec.obs_dim, self.spec.act_dim, self.buffer.top_k)
            self.buffer.n_episodes = self.counters.episodes
            self.refill_until = step + self.cfg.warmup_steps
            print(f"grd-viz: no replay buffer of step {step} beside {ckpt.path}; refilling it with "
                  f"{self.cfg.warmup_steps} steps of random actions before updating again", file=sys.stderr)

    def open_metrics(self, ckpt, resumed_here: bool) -> None:
        """metrics.jsonl, with a resumed run's lines up to its checkpoint's step."""
        self.metrics = MetricsLog(self.run_dir / runfolder.METRICS,
                                  keep_until=self.counters.step if ckpt is not None else None,
                                  source=ckpt.path.parent / runfolder.METRICS if ckpt is not None else None,
                                  last_step=self.saved_step)

    def reset_env(self) -> np.ndarray:
        return self.env.reset(seed=self.cfg.seed * 7919 + self.counters.episodes)[0]

    def collect(self, obs: np.ndarray) -> np.ndarray:
        """One env step (uniform random during warm-up or refill) into the buffer; at an episode's
        end its delayed return R, the one reward the learner sees."""
        c, spec = self.counters, self.spec
        if c.step < self.refill_until:
            action = self.rng.uniform(np.asarray(spec.action_low), np.asarray(spec.action_high)).astype(np.float32)
        else:
            action = self.agent.act(obs)
        next_obs, delayed, term, trunc, info = self.env.step(action)
        self.buffer.add(obs, action, next_obs, term, info["dense_reward"])
        c.step += 1
        if not (term or trunc):
            return next_obs
        self.buffer.end_episode(delayed)
        c.episodes += 1
        self.event("episode", {"return": float(delayed), "length": int(info["episode_length"])})
        self.recent = [*self.recent[-9:], float(delayed)]
        self.post["return"] = f"{np.mean(self.recent):.1f}"
        return self.reset_env()

    def update(self) -> None:
        """The updates owed for this step (``updates_per_step``): the generative model, then SAC."""
        c = self.counters
        c.update_credit += self.cfg.updates_per_step
        while c.update_credit >= 1.0:
            c.update_credit -= 1.0
            if self.updates_here == 0 and self.cfg.compile and self.cfg.progress:
                self.bar.write("grd-viz: compiling the updates (torch.compile, once per process; --no-compile skips "
                               "it)")
            self.add_metrics(self.agent.update(self.buffer, self.rng))
            self.n_sum += 1
            self.updates_here += 1
            c.updates += 1

    def add_metrics(self, metrics: dict[str, torch.Tensor]) -> None:
        """An update's metrics, kept until :data:`FOLD_EVERY` of them (or the log) are summed:
        a sum at each update is a torch op per metric per step, each run right after an update's
        program, where an op costs the most."""
        self.pending.append(metrics)
        if len(self.pending) >= FOLD_EVERY:
            self.fold_metrics()

    def fold_metrics(self) -> None:
        """The kept metrics into the interval's sums, one stacked sum per metric."""
        for k in dict.fromkeys(k for m in self.pending for k in m):
            total = torch.stack([m[k] for m in self.pending if k in m]).sum()
            self.sums[k] = self.sums[k] + total if k in self.sums else total
        self.pending = []

    def log(self) -> None:
        """A 'train' line: the interval's mean update metrics, speed, counts and kept edges."""
        now, c = time.perf_counter(), self.counters
        self.fold_metrics()
        rec = {k: float(v) / self.n_sum for k, v in self.sums.items()} if self.n_sum else {}
        rec.update({"sps": (c.step - self.s_log) / max(now - self.t_log, 1e-9), "updates": c.updates,
                    "episodes": c.episodes})
        self.t_log, self.s_log = now, c.step
        masks = self.agent.redistributor.masks()
        if masks is not None:
            rec.update({f"kept/{k}": int(v.sum()) for k, v in masks["greedy"].items()})
        self.event("train", rec)
        self.sums, self.n_sum = {}, 0
        self.post.update({name: f"{rec[k]:.2g}" for k,
                          name in (("loss/rew", "L_rew"), ("loss/dyn", "L_dyn")) if k in rec})
        self.bar.set_postfix(self.post, refresh=False)

    def eval_due(self) -> bool:
        """Every ``eval_every`` steps, and at the last step (once)."""
        cfg, step = self.cfg, self.counters.step
        if cfg.eval_episodes <= 0 or (step % cfg.eval_every and step != cfg.steps):
            return False
        return not (len(self.history) and int(self.history.step[-1]) == step)  # the history's tensors: not every step

    def evaluate(self) -> None:
        """Deterministic episodes on their own seeds; the history entry with this moment's masks
        and, for a method with masks, the evidence of its reward edges on the buffer."""
        ev = evaluate(self.agent, self.eval_env, self.cfg.eval_episodes, self.cfg.seed + EVAL_SEED_OFFSET)
        masks = masks_of(self.agent, self.spec.obs_dim)
        self.history.append(self.counters.step, ev, masks)
        self.best_return = max(self.best_return, ev["eval_return"])
        if masks is not None:
            ev["p_edge"] = {k: rounded(masks["probs"][k]) for k in ("s2r", "a2r")}
            ev["kept"] = {k: int(v.sum()) for k, v in masks["greedy"].items()}
            if self.cfg.evidence:
                self.take_evidence(ev)
            elif self.history.evidence:  # a run resumed with --no-evidence: its history stays one row an evaluation
                self.history.add_evidence(None, self.spec.obs_dim + self.spec.act_dim)
        self.event("eval", ev, {"masks": masks, "agent": self.agent,
                                "evidence_labels": {"state": self.spec.obs_labels, "action": self.spec.act_labels}})
        self.post["eval"] = f"{ev['eval_return']:.1f}"
        self.bar.set_postfix(self.post, refresh=False)

    def take_evidence(self, ev: dict[str, Any]) -> None:
        """The evidence of every reward edge on the buffer's episodes (grd_viz.learn.evidence),
        into the history and, summed up, the eval record; with ``--reward-edges evidence`` the
        agent uses the edges it confirms from now on."""
        t0 = time.perf_counter()
        found = evidence.take(self.buffer, (self.spec.obs_labels, self.spec.act_labels), self.counters.step,
                              self.cfg.seed, evidence.EvidenceSettings(folds=self.cfg.evidence_splits,
                                                                       min_episodes=self.cfg.evidence_min_episodes))
        self.history.add_evidence(found, self.spec.obs_dim + self.spec.act_dim)
        if found is None:
            return
        self.evidence = found
        ev["evidence"] = {"states": {k: found.states(k) for k in ("state", "action")}, "floor": found.floor,
                          "placebo_rate": found.placebo_rate(), "calibrated": found.calibrated,
                          "episodes": found.episodes,
                          "seconds": round(time.perf_counter() - t0, 3)}
        if self.cfg.reward_edges == "evidence":
            self.agent.use_evidence(found)

    def write_checkpoint(self) -> None:
        """Buffer first, under its step's name; then the checkpoint; then the older buffers go
        (a kill between any two leaves a checkpoint with its own buffer beside it). A disk that
        cannot hold them is found before a byte is written; a write that fails midway leaves no
        part of itself (a buffer without its checkpoint is removed) and one line saying so."""
        cfg, step = self.cfg, self.counters.step
        payload = capture(cfg, self.spec, self.agent, self.counters, self.history, self.best_return, self.rng,
                          self.evidence)
        need = payload_bytes(payload) + (self.buffer.saved_bytes() if cfg.save_buffer else 0)
        what = f"the checkpoint of step {step}"
        runfolder.check_space(self.run_dir, need, what, self.saved_step)
        bpath = runfolder.buffer_path(self.run_dir, step)
        try:
            if cfg.save_buffer:
                self.buffer.save(bpath, step)
            save_atomic(payload, self.ckpt_path)
        except (OSError, RuntimeError) as e:  # torch.save reports a full disk as a RuntimeError
            if self.saved_step != step:
                bpath.unlink(missing_ok=True)
            raise runfolder.write_failed(self.run_dir, e, what, need, self.saved_step) from None
        self.saved_step = self.metrics.last_step = step
        runfolder.prune_buffers(self.run_dir, keep=step if cfg.save_buffer else None)

    def event(self, kind: str, record: dict[str, Any], extra: dict[str, Any] | None = None, write: bool = True) -> None:
        """A metrics.jsonl line (``write``); ``on_event`` also gets ``extra`` (live objects)."""
        record = {"kind": kind, "step": self.counters.step, "time": round(time.time(), 3), **record}
        if write:
            self.metrics.write(record)
        if self.on_event is not None:
            self.on_event(kind, {**record, **(extra or {})})

    def start_bar(self) -> None:
        """The progress bar; its postfix: the collected episodes' return (what SB3 and CleanRL
        show), the last evaluation's, and L_rew and L_dyn under their names."""
        from tqdm import tqdm

        cfg, step = self.cfg, self.counters.step
        self.bar = tqdm(total=cfg.steps, initial=step, disable=not cfg.progress, unit="step", dynamic_ncols=True,
                        desc=f"{cfg.method} {task_name(cfg.env)}")
        last = float(self.history.eval_return[-1]) if len(self.history) else None
        self.post = {"return": "-", "eval": "-" if last is None else f"{last:.1f}"}
        self.t_log, self.s_log = time.perf_counter(), step
        if cfg.eval_episodes > 0 and cfg.steps < cfg.eval_every and step < cfg.steps:
            print(f"grd-viz: --steps {cfg.steps} is below --eval-every {cfg.eval_every}: the run evaluates once, "
                  f"at its last step", file=sys.stderr)
