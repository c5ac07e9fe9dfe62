"""Live training plots: ``grd-viz train --rerun-save/--rerun-spawn/--rerun-serve/--rerun-connect``.

:class:`LiveLogger` is the trainer's ``on_event`` callback. It never logs on the training thread:
each event is put on a bounded queue (dropped, and counted, if the queue is full) and a worker
thread turns it into Rerun calls. A sink that fails (nothing listens, the viewer was closed) is
reported once and dropped; training, metrics.jsonl and checkpoints go on regardless.

Entities (timeline ``step`` = environment steps, which a resumed run continues):

``train/<metric>``               every loss and SAC figure of a logging interval, ``train/sps``
``train/kept/<mask>``            kept edges per mask
``episode/return``               the delayed return of every collected episode
``eval/return``, ``eval/reward_corr``, ``eval/reward_mse``   one row per evaluation
``eval/p_edge/{s2r,a2r}/<i>``    P(edge) of every reward-parent candidate, named by its label
``graph``, ``graph_view``           the causal graph at each evaluation: its structure (GraphNodes /
                                 GraphEdges) and its drawing (Points2D, Arrows2D by P(edge))
``eval/figure_a1/step_<N>/{grounded,redistributed}``  the first eval episode's two per-step
                                 rewards at evaluation N, on the ``episode_step`` timeline
``eval/frames``                  optionally the rendered eval episode every E evaluations
"""

from __future__ import annotations

import hashlib
import queue
import sys
import threading
import time
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from grd_viz.errors import GrdVizError
from grd_viz.view.rerun_io import Opened, log_graph, open_sink
from grd_viz.view.sinks import Sink
from grd_viz.view.style import GROUNDED, REDISTRIBUTED, rgb

FIGURE_A1 = "eval/figure_a1"
CURVE_COLORS = {"grounded": rgb(GROUNDED), "redistributed": rgb(REDISTRIBUTED)}


def blueprint() -> rrb.Blueprint:
    """Returns, reward tracking, losses and the graph at a glance."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.TimeSeriesView(name="Returns (episodes collected, evaluations)", origin="/",
                                   contents=["/episode/return", "/eval/return"]),
                rrb.TimeSeriesView(name="Reward tracking: corr(r~, r) and error", origin="/eval",
                                   contents=["/eval/reward_corr", "/eval/reward_mse"]),
                rrb.TimeSeriesView(name="Losses", origin="/train", contents=["/train/loss/**", "/train/sac/**"]),
            ),
            rrb.Vertical(
                rrb.Spatial2DView(name="Causal graph at the latest evaluation (the reward and its ancestors)",
                                  origin="/graph_view"),
                rrb.TimeSeriesView(name="P(edge) into r_t", origin="/eval/p_edge"),
                rrb.Tabs(
                    rrb.TimeSeriesView(name="Kept edges per mask", origin="/train/kept"),
                    rrb.TimeSeriesView(name="Figure A1 per evaluation (timeline: episode_step)",
                                       origin=f"/{FIGURE_A1}"),
                    rrb.Spatial2DView(name="Eval frames", origin="/eval/frames"),
                ),
            ),
        ),
        collapse_panels=True,
    )


class LiveLogger:
    """``on_event`` for :func:`grd_viz.learn.trainer.train` that streams the run to a Rerun sink."""

    def __init__(self, sink: Sink, frames_every: int = 0, frame_size: tuple[int, int] = (320, 240),
                 frame_stride: int = 10, queue_size: int = 4096, echo=None):
        self.sink, self.frames_every, self.frame_size, self.frame_stride = sink, frames_every, frame_size, frame_stride
        self.q: queue.Queue = queue.Queue(maxsize=queue_size)
        self.dropped = 0
        self.alive = False
        self.stopped_reason: str | None = None
        self.n_evals = 0
        self._echo = echo or (lambda msg: print(f"grd-viz: {msg}", file=sys.stderr))
        self._opened: Opened | None = None
        self._worker: threading.Thread | None = None
        self._labels: dict[str, list[str]] = {}
        self._render_env = None

    # ------------------------------------------------------------------ the trainer's side
    def __call__(self, kind: str, record: dict[str, Any]) -> None:
        if kind == "start":
            self._start(record)
            return
        if kind == "end":
            self.close()
            return
        if not self.alive:
            return
        if kind == "eval":
            self.n_evals += 1
            record = dict(record)
            masks, agent = record.pop("masks", None), record.pop("agent", None)
            if masks is not None:
                record["_graph"] = self._graph(masks)
            if self.frames_every and agent is not None and self.n_evals % self.frames_every == 0:
                record["_frames"] = self._render_episode(agent)
        try:
            self.q.put_nowait((kind, record))
        except queue.Full:
            self.dropped += 1

    def _start(self, rec: dict[str, Any]) -> None:
        spec, cfg = rec["spec"], rec["config"]
        self._spec, self._cfg = spec, cfg
        self._labels = {"s2r": list(spec.obs_labels), "a2r": list(spec.act_labels)}
        # one recording id per run folder: a resumed run continues the same recording and timeline
        rid = hashlib.sha1(f"{rec['run_dir']}|{cfg.env}|{cfg.method}|{cfg.seed}".encode()).hexdigest()[:32]
        self.rec = rr.RecordingStream("grd-viz-train", recording_id=rid)
        try:
            self._opened = open_sink(self.rec, self.sink, blueprint())
        except GrdVizError as e:
            self._stop(f"live logging is off: {e}; training goes on")
            return
        self.alive = True
        self._echo(f"live logging: {self.sink.describe()}")
        self.rec.send_recording_name(f"{cfg.method} {cfg.env} seed {cfg.seed}")
        self.q.put_nowait(("_static", {}))
        self._worker = threading.Thread(target=self._run, name="grd-viz-live", daemon=True)
        self._worker.start()

    def _graph(self, masks):
        from grd_viz.view.graph import MaskSet, reward_graph

        ms = MaskSet.from_arrays({k: v.numpy() for k, v in masks["probs"].items()},
                                 {k: v.numpy() for k, v in masks["greedy"].items()},
                                 self._spec.obs_labels, self._spec.act_labels,
                                 None if masks.get("compact") is None else masks["compact"].numpy())
        return reward_graph(ms, slices=2)

    def _render_episode(self, agent) -> list[np.ndarray]:
        from grd_viz.envs.make import make_env
        from grd_viz.learn.trainer import EVAL_SEED_OFFSET
        from grd_viz.view.rollout import track_camera

        try:
            if self._render_env is None:
                w, h = self.frame_size
                self._render_env = make_env(self._cfg.env, self._cfg.env_kwargs, self._cfg.max_episode_steps,
                                            render_mode="rgb_array", width=w, height=h)
                track_camera(self._render_env)
            env = self._render_env
            obs, _ = env.reset(seed=self._cfg.seed + EVAL_SEED_OFFSET)
            frames, t, done = [], 0, False
            while not done:
                if t % self.frame_stride == 0:
                    frames.append(env.render())
                obs, _, term, trunc, _ = env.step(agent.act(obs, deterministic=True))
                done, t = term or trunc, t + 1
            return frames
        except Exception as e:  # rendering is optional: a missing renderer must not stop training
            self._echo(f"eval frames are off: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}")
            self.frames_every = 0
            return []

    # ------------------------------------------------------------------ the worker's side
    def _run(self) -> None:
        last_flush = time.monotonic()
        while True:
            try:
                item = self.q.get(timeout=1.0)
            except queue.Empty:
                item = None
            if item is not None and item[0] == "_close":
                return
            try:
                if item is not None and item[0] == "_static":
                    self._log_static()
                elif item is not None:
                    self._log(*item)
                now = time.monotonic()
                if now - last_flush > 5.0:  # a lost viewer shows up as a failed flush
                    last_flush = now
                    self._opened.flush(timeout=20.0)
            except Exception as e:
                self._stop(f"live logging stopped ({str(e).splitlines()[0] if str(e) else type(e).__name__}); "
                           f"training goes on, metrics and checkpoints are still written")
                try:
                    self.rec.disconnect()
                except Exception:
                    pass
                return

    def _log(self, kind: str, r: dict[str, Any]) -> None:
        rec = self.rec
        rec.set_time("step", sequence=int(r["step"]))
        if kind == "train":
            for k, v in r.items():
                if k in ("kind", "step") or v is None or not isinstance(v, (int, float)):
                    continue
                rec.log(f"train/{k}", rr.Scalars(float(v)))
        elif kind == "episode":
            rec.log("episode/return", rr.Scalars(float(r["return"])))
        elif kind == "eval":
            for k in ("return", "reward_corr", "reward_mse"):
                v = r.get(f"eval_{k}" if k == "return" else k)
                if v is not None:
                    rec.log(f"eval/{k}", rr.Scalars(float(v)))
            for name, probs in (r.get("p_edge") or {}).items():
                for i, p in enumerate(probs):
                    rec.log(f"eval/p_edge/{name}/{i}", rr.Scalars(float(p)))
            if "_graph" in r:
                log_graph(rec, "graph", r["_graph"])
            self._log_curve(int(r["step"]), r.get("curve") or {})
            for j, frame in enumerate(r.get("_frames") or []):
                rec.set_time("episode_step", sequence=j * self.frame_stride)
                rec.log("eval/frames", rr.Image(frame).compress(jpeg_quality=80))
            rec.reset_time()

    def _log_curve(self, step: int, curve: dict[str, list[float] | None]) -> None:
        for name, values in curve.items():
            if values is None:
                continue
            ent = f"{FIGURE_A1}/step_{step:08d}/{name}"
            self.rec.log(ent, rr.SeriesLines(names=f"{name} (eval at step {step})", colors=CURVE_COLORS[name]),
                         static=True)
            self.rec.send_columns(ent, indexes=[rr.TimeColumn("episode_step", sequence=np.arange(len(values)))],
                                  columns=rr.Scalars.columns(scalars=np.asarray(values, np.float64)))

    def _log_static(self) -> None:
        """Series names: every P(edge) line carries its dimension's label."""
        for name, labels in self._labels.items():
            for i, lab in enumerate(labels):
                self.rec.log(f"eval/p_edge/{name}/{i}", rr.SeriesLines(names=f"{name}: {lab}"), static=True)

    @property
    def opened(self) -> Opened | None:
        return self._opened

    # ------------------------------------------------------------------ teardown
    def _stop(self, reason: str) -> None:
        if self.stopped_reason is None:
            self.stopped_reason = reason
            self._echo(reason)
        self.alive = False

    def close(self) -> None:
        if self._render_env is not None:
            self._render_env.close()
            self._render_env = None
        if self._worker is None:
            return
        if self.alive:
            try:
                self.q.put(("_close", {}), timeout=30)
            except queue.Full:
                pass
            self._worker.join(timeout=60)
        self._worker = None
        if self.alive and self._opened is not None:
            err = self._opened.close(timeout=20.0)
            if err:
                self._stop(f"live logging: the last data may not have reached the viewer ({err})")
            self.alive = False
        if self.dropped:
            self._echo(f"live logging dropped {self.dropped} events (the viewer could not keep up)")
