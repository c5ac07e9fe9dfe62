"""Replay performance: a 1000-step HalfCheetah replay at 320x240 against pure MuJoCo rendering of
the same frames, measured side by side in one run.

    python bench/replay.py [CKPT] [--steps 1000] [--memory-episodes 10 --memory-steps 200]

Prints:
  1. pure ``mujoco.Renderer`` time for the replay's 1000 states (update_scene + render), the full
     replay's time (policy, reward model, attributions, JPEG encoding, Rerun logging to an .rrd),
     and their ratio (target <= 1.25);
  2. ``--no-render`` and ``--scene3d`` replays of the same episode as a fraction of the rendered
     one (target < 5% each);
  3. the .rrd size per 1000 rendered steps at the default settings (target < 8 MB);
  4. resident memory after each of a 10-episode replay (target: flat, no per-episode growth).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import rerun as rr  # noqa: E402

from grd_viz.learn.evaluation import steps  # noqa: E402
from grd_viz.learn.runstate import load_checkpoint  # noqa: E402
from grd_viz.store.shipped import default_checkpoint  # noqa: E402
from grd_viz.view.replay.options import ReplayOptions  # noqa: E402
from grd_viz.view.replay.run import open_replay_env, replay  # noqa: E402
from grd_viz.view.rollout import open_env, single_thread  # noqa: E402


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def timed_replay(ckpt, opts: ReplayOptions, path: Path) -> float:
    rec = rr.RecordingStream("bench-replay")
    rec.save(path)
    env = open_replay_env(ckpt, opts)
    t = time.perf_counter()
    replay(ckpt, rec, opts, env=env, echo=lambda s: None)
    rec.flush(timeout_sec=60)
    dt = time.perf_counter() - t
    rec.disconnect()
    return dt


def pure_render(ckpt, n: int, width: int, height: int, seed: int) -> float:
    """The same episode's states, rendered with mujoco.Renderer alone (what the replay cannot avoid)."""
    import mujoco

    env = open_env(ckpt, max_steps=n)
    agent = ckpt.agent()
    states = []
    with single_thread():
        for _st in steps(agent, env, seed, 0, n):
            u = env.unwrapped
            states.append((u.data.qpos.copy(), u.data.qvel.copy()))
    u = env.unwrapped
    model, data = u.model, mujoco.MjData(u.model)
    renderer = mujoco.Renderer(model, height=height, width=width)
    cam = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, cam)
    cam.distance = 4.0  # the v5 envs' default camera distance
    t = time.perf_counter()
    for qpos, qvel in states:
        data.qpos[:], data.qvel[:] = qpos, qvel
        mujoco.mj_forward(model, data)
        cam.lookat[:] = data.xpos[1]  # track the torso like the env's camera
        renderer.update_scene(data, camera=cam)
        renderer.render()
    dt = time.perf_counter() - t
    renderer.close()
    env.close()
    return dt


def episode_entities(path: Path) -> int:
    """How many entities a replay logs per episode (those under ``.../ep0``)."""
    from rerun.chunk import RrdReader

    return len({str(ch.entity_path) for ch in RrdReader(str(path)).stream().to_chunks()
                if "/ep0" in str(ch.entity_path)})


def sdk_control(path: Path, episodes: int, steps_: int, n_entities: int) -> float:
    """RSS growth per episode of the Rerun SDK alone with the replay's logging pattern: new
    per-episode entities, scalar columns every 50 steps, one 5 KB JPEG-sized blob per step."""
    import gc

    rec = rr.RecordingStream("bench-control")
    rec.save(path)
    blob, marks = os.urandom(5000), []
    for k in range(episodes):
        for j in range(n_entities):
            rec.log(f"reward/ep{k}/x{j}", rr.SeriesLines(names=f"x{j}"), static=True)
        for c in range(0, steps_, 50):
            t = np.arange(c, min(c + 50, steps_)) + k * steps_
            for i in t:
                rec.set_time("step", sequence=int(i))
                rec.log("camera", rr.EncodedImage(contents=blob, media_type="image/jpeg"))
            for j in range(n_entities):
                rec.send_columns(f"reward/ep{k}/x{j}", indexes=[rr.TimeColumn("step", sequence=t)],
                                 columns=rr.Scalars.columns(scalars=np.random.rand(len(t))))
        rec.flush(timeout_sec=60)
        gc.collect()
        marks.append(rss_mb())
    rec.disconnect()
    return (marks[-1] - marks[1]) / max(len(marks) - 2, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", nargs="?", default=None)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--memory-episodes", type=int, default=10)
    ap.add_argument("--memory-steps", type=int, default=200)
    a = ap.parse_args()
    ckpt = load_checkpoint(a.checkpoint or default_checkpoint())
    print(f"checkpoint {ckpt.path} ({ckpt.env.id}, step {ckpt.step})")
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        base = ReplayOptions(seed=a.seed, max_steps=a.steps)
        # warm-up (imports, GL context) so neither side pays it
        timed_replay(ckpt, ReplayOptions(seed=a.seed, max_steps=20), Path(tmp) / "warm.rrd")
        pure = pure_render(ckpt, a.steps, base.width, base.height, a.seed)
        full_path = Path(tmp) / "full.rrd"
        full = timed_replay(ckpt, base, full_path)
        size = full_path.stat().st_size / 1e6 * 1000 / a.steps
        nr = timed_replay(ckpt, ReplayOptions(seed=a.seed, max_steps=a.steps, render=False), Path(tmp) / "nr.rrd")
        s3 = timed_replay(ckpt, ReplayOptions(seed=a.seed, max_steps=a.steps, scene3d=True), Path(tmp) / "s3.rrd")
        out.update(steps=a.steps, pure_render_s=round(pure, 2), replay_s=round(full, 2),
                   replay_over_render=round(full / pure, 3), no_render_s=round(nr, 2),
                   no_render_fraction=round(nr / full, 4), scene3d_s=round(s3, 2), scene3d_fraction=round(s3 / full, 4),
                   rrd_mb_per_1000_rendered_steps=round(size, 2))
        print(f"pure mujoco.Renderer, {a.steps} frames: {pure:6.2f} s")
        print(f"replay (render + policy + reward + attributions + JPEG + Rerun): {full:6.2f} s  "
              f"-> {full / pure:.3f}x rendering (target <= 1.25)")
        print(f"--no-render: {nr:5.2f} s = {100 * nr / full:.1f}% of the rendered replay (target < 5%)")
        print(f"--scene3d:   {s3:5.2f} s = {100 * s3 / full:.1f}% of the rendered replay (target < 5%)")
        print(f".rrd size: {size:.2f} MB per 1000 rendered steps (target < 8 MB)")
        # memory over a multi-episode replay
        rec = rr.RecordingStream("bench-memory")
        rec.save(Path(tmp) / "mem.rrd")
        marks: list[float] = []
        opts = ReplayOptions(seed=a.seed, max_steps=a.memory_steps, episodes=a.memory_episodes)
        replay(ckpt, rec, opts, echo=lambda s: marks.append(round(rss_mb(), 1)))  # echo: at each episode's end
        rec.disconnect()
        growth = (marks[-1] - marks[1]) / max(len(marks) - 2, 1)
        control = sdk_control(Path(tmp) / "control.rrd", a.memory_episodes, a.memory_steps,
                              n_entities=episode_entities(full_path))
        out.update(memory_mb_after_each_episode=marks, memory_growth_mb_per_episode=round(growth, 2),
                   rerun_sdk_alone_growth_mb_per_episode=round(control, 2))
        print(f"RSS after each of {a.memory_episodes} episodes ({a.memory_steps} rendered steps each): {marks} MB")
        print(f"growth after the first episode: {growth:+.2f} MB per episode; the Rerun SDK alone, logging the "
              f"same number of new per-episode entities and rows (no model, no env): {control:+.2f} MB per episode")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
