"""A replay, set up once, each episode streamed, torn down (the shape of Rerun's own examples):
:class:`Replay` opens the env, the models, one thread, the progress bar and the video;
:meth:`Replay.run` streams its episodes; leaving it closes them. :func:`replay` is the whole of it."""

from __future__ import annotations

import math
from contextlib import ExitStack

import numpy as np
import rerun as rr

from grd_viz.envs.labels import by_quantity
from grd_viz.errors import GrdVizError, NoFramesError
from grd_viz.learn.evaluation import steps
from grd_viz.learn.runstate import Checkpoint
from grd_viz.process import check_interrupt
from grd_viz.view import entities as E
from grd_viz.view import rerun_io
from grd_viz.view.replay.dynamics import Beliefs
from grd_viz.view.replay.layout import blueprint
from grd_viz.view.replay.options import ReplayOptions
from grd_viz.view.replay.streams import CHUNK, Columns, Scene, encode_jpeg
from grd_viz.view.rollout import (
    EpisodeSummary,
    attributions,
    check_comparable,
    close_env,
    open_env,
    reward_parents,
    single_thread,
    summarize,
)
from grd_viz.view.style import GROUNDED, REDISTRIBUTED, rgb


def open_replay_env(ckpt: Checkpoint, opts: ReplayOptions):
    """The env a replay runs on (checked and, unless --no-render / --scene3d, rendering)."""
    return open_env(ckpt, opts.env_id, render=opts.render and not opts.scene3d, width=opts.width,
                    height=opts.height, max_steps=opts.max_steps)


class Models:
    """The models a replay scores each chunk with: the checkpoint's agent, the compared ones that
    have a per-step reward model, what the learned model believes (with --dynamics or edits), and
    the reward parents' indices and their plots by physical quantity."""

    def __init__(self, ckpt: Checkpoint, agent, opts: ReplayOptions, compare: list[Checkpoint]):
        self.ckpt, self.opts, self.agent = ckpt, opts, agent
        self.others = [(f"{o.method}_s{o.config.seed}", a) for o in compare if (a := o.agent()).has_reward_model]
        self.beliefs = Beliefs(agent, ckpt, opts) if ckpt.masks is not None and (opts.dynamics or opts.edits) else None
        self.s_par, self.a_par = reward_parents(ckpt)
        self.groups = by_quantity(ckpt.obs_labels, self.s_par)  # parents: one plot per quantity


class Episode:
    """One episode's logging: its static series, then each chunk of steps as columns, the running
    sums carried from chunk to chunk, and its summary at the end."""

    def __init__(self, rec: rr.RecordingStream, cols: Columns, models: Models, k: int):
        self.rec, self.cols, self.m, self.k = rec, cols, models, k
        self.sums = {"grounded": 0.0, "redistributed": 0.0, "edited": 0.0}
        self.grounded: list[float] = []
        self.redistributed: list[float] = []
        self._log_static()

    def _log_static(self) -> None:
        rec, k, m, ckpt = self.rec, self.k, self.m, self.m.ckpt
        for name, color in {"grounded": rgb(GROUNDED), "redistributed": rgb(REDISTRIBUTED)}.items():
            rec.log(E.reward(k, name), rr.SeriesLines(names=f"{name} (ep {k})", colors=color), static=True)
            rec.log(E.running_sum(k, name), rr.SeriesLines(names=f"sum {name} (ep {k})", colors=color), static=True)
        for n, _ in m.others:
            rec.log(E.reward(k, f"redistributed_{n}"), rr.SeriesLines(names=f"redistributed {n} (ep {k})"), static=True)
        rec.log(E.running_sum(k, "delayed"), rr.SeriesPoints(names=f"delayed return R (ep {k})", markers="diamond",
                                                             marker_sizes=6.0), static=True)
        for q, idx in m.groups.items():
            rec.log(E.parents(q, k), rr.SeriesLines(names=[ckpt.obs_labels[i] for i in idx]), static=True)
        rec.log(E.action(k), rr.SeriesLines(names=list(ckpt.act_labels)), static=True)
        if len(m.s_par) + len(m.a_par):
            rec.log(E.contribution(k), rr.SeriesLines(names=[ckpt.obs_labels[i] for i in m.s_par]
                                                      + [ckpt.act_labels[j] for j in m.a_par]), static=True)
        if m.beliefs is not None:
            m.beliefs.log_static(rec, k)

    def chunk(self, buf: list) -> None:
        """Score and log a chunk of (global step, Step) rows."""
        m, k = self.m, self.k
        rows = {name: np.array([getattr(s, attr) for _, s in buf], np.float32)
                for name, attr in (("obs", "obs"), ("act", "action"), ("next_obs", "next_obs"))}
        pred = m.agent.predicted_reward(rows["obs"], rows["act"], rows["next_obs"])
        extra = {n: a.predicted_reward(rows["obs"], rows["act"], rows["next_obs"]) for n, a in m.others}
        contrib = self._contributions(rows)
        believed = m.beliefs.chunk(k, [s.t for _, s in buf], rows, pred) if m.beliefs is not None else None
        for row, (g, st) in enumerate(buf):
            v: dict = {E.reward(k, "grounded"): st.grounded}
            if believed is not None:
                v.update(believed[row])
            self._add(v, "grounded", st.grounded)
            if E.reward(k, "edited") in v:
                self._add(v, "edited", v[E.reward(k, "edited")])
            if pred is not None:
                v[E.reward(k, "redistributed")] = float(pred[row])
                self._add(v, "redistributed", float(pred[row]))
            for n, p in extra.items():
                v[E.reward(k, f"redistributed_{n}")] = float(p[row])
            for q, idx in m.groups.items():
                v[E.parents(q, k)] = rows["obs"][row, idx]
            v[E.action(k)] = rows["act"][row]
            if contrib is not None:
                v[E.contribution(k)] = contrib[row]
            self.cols.add(g, st.t, v)
        self.cols.flush()
        if contrib is not None:
            self._log_ranked(buf, contrib)
        self.grounded += [s.grounded for _, s in buf]
        if pred is not None:
            self.redistributed += pred.tolist()

    RANKED = 8  # the inputs a step's ranked contributions list

    def _log_ranked(self, buf: list, contrib: np.ndarray) -> None:
        """Each step's contributions to r~, largest first, as a short text with bars (one column send)."""
        m, ckpt = self.m, self.m.ckpt
        names = [ckpt.obs_labels[i] for i in m.s_par] + [ckpt.act_labels[j] for j in m.a_par]
        texts = []
        for row, (_, st) in enumerate(buf):
            c = contrib[row]
            order = np.argsort(-np.abs(c))[:self.RANKED]
            top = float(np.abs(c[order[0]])) or 1.0
            lines = [f"**Step {st.t}** of episode {self.k}: what r~ rests on (gradient x input)", "",
                     "| input | contribution | |", "| --- | ---: | --- |"]
            lines += [f"| {names[i]} | {c[i]:+.3f} | {'█' * max(1, round(12 * abs(c[i]) / top))} |" for i in order]
            texts.append("\n".join(lines))
        self.rec.send_columns(E.CONTRIBUTION_RANKED, indexes=[rr.TimeColumn("step", sequence=[g for g, _ in buf]),
                                                              rr.TimeColumn("episode_step",
                                                                            sequence=[s.t for _, s in buf])],
                              columns=rr.TextDocument.columns(text=texts, media_type=["text/markdown"] * len(texts)))

    def _add(self, v: dict, series: str, x: float) -> None:
        self.sums[series] += x
        v[E.running_sum(self.k, series)] = self.sums[series]

    def _contributions(self, rows: dict[str, np.ndarray]) -> np.ndarray | None:
        m = self.m
        if not m.opts.contributions or not len(m.s_par) + len(m.a_par):
            return None
        attr = attributions(m.agent, rows["obs"], rows["act"], rows["next_obs"])
        return None if attr is None else np.concatenate([attr[0][:, m.s_par], attr[1][:, m.a_par]], axis=1)

    def end(self, seed: int, g: int) -> tuple[EpisodeSummary, list[str]]:
        """The delayed return at the last step, the summary on its own timeline, what to print."""
        rec, k = self.rec, self.k
        has_model = self.m.agent.has_reward_model
        s = summarize(k, seed, np.array(self.grounded), np.array(self.redistributed) if has_model else None)
        rec.set_time("step", sequence=g - 1)
        rec.set_time("episode_step", sequence=s.length - 1)
        rec.log(E.running_sum(k, "delayed"), rr.Scalars(s.grounded_return))
        more = self.m.beliefs.end_episode(rec, k, s.redistributed_return) if self.m.beliefs is not None else []
        rec.set_time("episode", sequence=k)
        rec.log(E.summary("return"), rr.Scalars(s.grounded_return))
        if math.isfinite(s.redistributed_return):
            rec.log(E.summary("redistributed_return"), rr.Scalars(s.redistributed_return))
        for name in ("corr", "mse"):
            x = getattr(s, name)
            if math.isfinite(x):
                rec.log(E.summary(name), rr.Scalars(x))
        rec.log(E.summary("text"), rr.TextLog(s.line()))
        rec.reset_time()
        return s, more


class Replay:
    """One replay of a loaded checkpoint and its agent, as a ``with`` block. Making it checks the
    options, the compared checkpoints and the edits; entering opens the env (unless given one from
    :func:`open_replay_env`), one torch thread and the video; :meth:`run` streams every episode to
    a recording, under a progress bar; leaving closes them whatever happened. ``notice`` takes the
    one-line notices (an env without frames)."""

    def __init__(self, ckpt: Checkpoint, agent, opts: ReplayOptions, compare: list[Checkpoint] = (), env=None,
                 notice=None):
        opts.check()
        check_comparable(ckpt, list(compare))
        if opts.edits and ckpt.masks is None:
            raise GrdVizError(f"{ckpt.path}: method {ckpt.method!r} learns no causal graph to edit: --cut, --add and "
                              f"--set need a GRD checkpoint")
        self.ckpt, self.opts, self.env, self.notice = ckpt, opts, env, notice or (lambda line: None)
        self.models = Models(ckpt, agent, opts, list(compare))
        self._stack = ExitStack()

    def blueprint(self):
        """The viewer's layout for this replay."""
        return blueprint(self.ckpt, self.opts, self.models.s_par)

    def __enter__(self) -> Replay:
        with ExitStack() as stack:  # what is opened here is closed again if a later step fails
            self.env = self.env if self.env is not None else self._open_env()
            stack.callback(close_env, self.env)
            stack.enter_context(single_thread())
            self.video = _video(self.env, self.opts)
            if self.video is not None:
                stack.callback(self.video.close)
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc) -> None:
        self._stack.close()

    def _open_env(self):
        """The checkpoint's env; one that renders no frames replays rewards and states only (and
        says so), unless frames were asked for (NoFramesError)."""
        try:
            return open_replay_env(self.ckpt, self.opts)
        except NoFramesError:
            if self.opts.frames_asked():
                raise
            self.notice(f"{self.opts.env_id or self.ckpt.env.id} renders no frames; replaying rewards and states only")
            self.opts.render = False
            return open_replay_env(self.ckpt, self.opts)

    def run(self, rec: rr.RecordingStream, echo=print) -> list[EpisodeSummary]:
        """Every episode of ``opts.episodes``, logged to ``rec``; each one's summary line echoed."""
        _log_about(rec, self.ckpt, self.models)
        scene = Scene(rec, self.env) if self.opts.scene3d else None
        cols = Columns(rec)
        summaries, g = [], 0  # g: the global step
        with _Progress(self.ckpt, self.opts) as self.bar:
            for k in range(self.opts.episodes):
                summary, more, g = self._episode(rec, cols, scene, k, g)
                summaries.append(summary)
                self.bar.episode_done(k)
                for line in [summary.line(), *more]:
                    echo(line)
        if self.video is not None:
            echo(f"{self.video.path}: {self.video.frames} frames written")
        return summaries

    def _episode(self, rec, cols: Columns, scene, k: int, g: int) -> tuple[EpisodeSummary, list[str], int]:
        opts, models = self.opts, self.models
        render = opts.render and not opts.scene3d
        episode, buf, frames = Episode(rec, cols, models, k), [], []
        for st in steps(models.agent, self.env, opts.seed + k, opts.render_every if render else 0, opts.max_steps):
            check_interrupt()
            if st.frame is not None:
                rec.set_time("step", sequence=g)
                rec.set_time("episode_step", sequence=st.t)
                rec.log(E.CAMERA, rr.EncodedImage(contents=encode_jpeg(st.frame, opts.jpeg_quality),
                                                  media_type="image/jpeg"))
                if self.video is not None:
                    frames.append((st.t, st.frame))
            if scene is not None:
                scene.add(g)
            buf.append((g, st))
            g += 1
            self.bar.update(1)
            if len(buf) >= CHUNK or st.done:
                episode.chunk(buf)
                if scene is not None:
                    scene.flush()
                buf = []
        summary, more = episode.end(opts.seed + k, g)
        if self.video is not None:
            self.video.episode(frames, np.array(episode.grounded),
                               np.array(episode.redistributed) if models.agent.has_reward_model else None)
        return summary, more, g


def replay(ckpt: Checkpoint, rec: rr.RecordingStream, opts: ReplayOptions | None = None,
           compare: list[Checkpoint] = (), echo=print, env=None, agent=None) -> list[EpisodeSummary]:
    """Roll a loaded checkpoint's policy (``agent``, by default the one the checkpoint built on
    load) out for ``opts.episodes`` episodes, logging to ``rec``."""
    opts = opts or ReplayOptions()
    with Replay(ckpt, agent if agent is not None else ckpt.agent(), opts, compare, env) as r:
        return r.run(rec, echo)


def _video(env, opts: ReplayOptions):
    """The .mp4 writer of ``--video`` (None without), at the env's real time."""
    if opts.video is None:
        return None
    from grd_viz.view.video import VideoWriter

    dt = float(getattr(env.unwrapped, "dt", 0.05) or 0.05)
    return VideoWriter(opts.video, fps=1.0 / (dt * opts.render_every))


class _Progress:
    """The replay's progress bar over its steps, its total cut to what is left when an episode
    ends early."""

    def __init__(self, ckpt: Checkpoint, opts: ReplayOptions):
        from tqdm import tqdm

        self.episodes = opts.episodes
        self.per_episode = min(opts.max_steps or ckpt.env.max_episode_steps,
                               ckpt.env.max_episode_steps or opts.max_steps)
        self.bar = tqdm(total=opts.episodes * self.per_episode if self.per_episode else None, disable=not opts.progress,
                        unit="step", desc="replay", dynamic_ncols=True, leave=False)

    def __enter__(self) -> _Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.bar.close()

    def update(self, n: int) -> None:
        self.bar.update(n)

    def episode_done(self, k: int) -> None:
        if self.per_episode:
            self.bar.total = self.bar.n + (self.episodes - k - 1) * self.per_episode
        self.bar.clear()


def _log_about(rec, ckpt: Checkpoint, models: Models) -> None:
    if ckpt.masks is not None:  # the same readable default as grd-viz graph: the reward and its ancestors
        from grd_viz.view.graph import MaskSet, reward_graph

        rerun_io.log_graph(rec, E.GRAPH, reward_graph(MaskSet.from_checkpoint(ckpt), slices=2), static=True)
    parents = (", ".join(ckpt.obs_labels[i] for i in models.s_par) if ckpt.masks is not None
               else "(no masks: all state dims)")
    from grd_viz.learn.edges import evidence_note, groups_note

    groups = groups_note(ckpt.evidence) if ckpt.evidence is not None else ""
    evidence = ("" if ckpt.evidence is None else
                f"The evidence of the reward edges: {evidence_note(ckpt.evidence)}\n\n"
                + (f"{groups}\n\n" if groups else ""))
    rec.log(E.ABOUT, rr.TextDocument(
        f"# {ckpt.env.id} · {ckpt.method} · step {ckpt.step}\n\n"
        f"Checkpoint `{ckpt.path}`.\n\nReward parents: {parents}.\n\n{evidence}"
        + (f"Compared with: {', '.join(n for n, _ in models.others)}.\n" if models.others else ""),
        media_type="text/markdown"), static=True)
