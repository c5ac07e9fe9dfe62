"""grd-viz replay and grd-viz figure: what the .rrd holds (read back with RrdReader), the Figure A1
data, and every refusal."""

import io
import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from grd_viz.cli import main
from grd_viz.envs.labels import by_quantity
from grd_viz.learn.evaluation import steps
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.learn.trainer import train
from grd_viz.view.entities import slug as _slug
from grd_viz.view.graph import MaskSet, reward_graph
from grd_viz.view.rollout import attributions, episode, open_env

from .conftest import tiny_config
from .rrd_util import read_rrd, scalar_series, vector_series

STEPS = 30


@pytest.fixture(scope="module")
def cheetah(tmp_path_factory):
    """A short HalfCheetah-v5 GRD checkpoint (100-step episodes, so it updates)."""
    tmp = tmp_path_factory.mktemp("cheetah")
    return train(tiny_config(tmp, env="HalfCheetah-v5", steps=300, warmup_steps=200, max_episode_steps=100,
                             eval_every=300, eval_episodes=1, checkpoint_every=300))


@pytest.fixture(scope="module")
def replayed(cheetah, tmp_path_factory):
    rrd = tmp_path_factory.mktemp("replay") / "r.rrd"
    assert main(["replay", str(cheetah), "--save", str(rrd), "--max-steps", str(STEPS), "--width", "64",
                 "--height", "48", "--seed", "3"]) == 0
    return read_rrd(rrd)


def _reference_rollout(ckpt, seed=3, n=STEPS):
    agent = ckpt.agent()
    env = open_env(ckpt)
    rows = list(steps(agent, env, seed, 0, n))
    env.close()
    return agent, rows


def test_replay_logs_one_row_per_step_of_both_rewards_equal_to_env_and_model(cheetah, replayed):
    ckpt = load_checkpoint(cheetah)
    agent, rows = _reference_rollout(ckpt)
    grounded = scalar_series(replayed["/reward/ep0/grounded"])
    pred = scalar_series(replayed["/reward/ep0/redistributed"])
    assert [t for t, _ in grounded] == list(range(STEPS)) == [t for t, _ in pred]
    np.testing.assert_allclose([v for _, v in grounded], [r.grounded for r in rows], rtol=1e-6)
    # the redistributed series is phi_rew (greedy masks) on the logged parent states and actions
    s_idx = [i for i, m in enumerate(ckpt.masks["greedy"]["s2r"].tolist()) if m > 0.5]
    obs = np.zeros((STEPS, ckpt.env.obs_dim), np.float32)
    groups = by_quantity(ckpt.obs_labels, s_idx)  # one entity per physical quantity
    assert len(groups) > 1 and sum(map(len, groups.values())) == len(s_idx)
    for q, idx in groups.items():
        parents = vector_series(replayed[f"/parents/{_slug(q)}/ep0"])
        assert [t for t, _ in parents] == list(range(STEPS)) and all(len(v) == len(idx) for _, v in parents)
        obs[:, idx] = [v for _, v in parents]
    act = np.array([v for _, v in vector_series(replayed["/action/ep0"])])
    assert act.shape == (STEPS, ckpt.env.act_dim)
    np.testing.assert_allclose([v for _, v in pred], agent.predicted_reward(obs, act.astype(np.float32), obs),
                               rtol=1e-4, atol=1e-5)
    # running sums and the delayed return at the last step
    sums = scalar_series(replayed["/return/ep0/grounded"])
    assert sums[-1][1] == pytest.approx(sum(r.grounded for r in rows), rel=1e-5)
    delayed = scalar_series(replayed["/return/ep0/delayed"])
    assert delayed == [(STEPS - 1, pytest.approx(sums[-1][1], rel=1e-5))]


def test_replay_frames_decode_to_the_requested_size(replayed):
    from PIL import Image

    frames = [r for r in replayed["/camera"] if not r["_static"]]
    assert len(frames) == STEPS
    blob = frames[0]["EncodedImage:blob"][0]
    img = Image.open(io.BytesIO(bytes(blob)))
    assert img.format == "JPEG" and img.size == (64, 48)


def test_replay_graph_holds_the_kept_edges_and_labels(cheetah, replayed):
    """The graph's structure, and its drawing: arrows coloured and sized by P(edge), reward
    parents orange, the same readable subgraph as the DAG's default."""
    ckpt = load_checkpoint(cheetah)
    g = reward_graph(MaskSet.from_checkpoint(ckpt), slices=2)
    row = replayed["/graph"][0]
    assert row["_static"]
    edges = {(e["first"], e["second"]) for e in row["GraphEdges:edges"]}
    assert edges == set(g.edges) and set(row["GraphNodes:node_ids"]) == set(g.nodes)
    assert any("velocity" in lab or "angle" in lab for lab in row["GraphNodes:labels"])
    arrows = replayed["/graph_view/edges"][0]
    assert len(arrows["Arrows2D:vectors"]) == g.number_of_edges()
    radii = np.array(arrows["Arrows2D:radii"], float)
    probs = np.array([d["prob"] for _, _, d in g.edges(data=True)])
    assert np.corrcoef(radii, probs)[0, 1] > 0.99  # width by P(edge)
    labelled = replayed["/graph_view/labelled"][0]
    assert "r_t" in labelled["Points2D:labels"] and labelled["Points2D:show_labels"] in (True, [True])


def test_replay_logs_labels_contributions_summary_and_a_blueprint(cheetah, replayed):
    ckpt = load_checkpoint(cheetah)
    names = [r["SeriesLines:names"] for r in replayed["/action/ep0"] if r["_static"]]
    assert names == [list(ckpt.act_labels)]
    s_par = [i for i, m in enumerate(ckpt.masks["greedy"]["s2r"].tolist()) if m > 0.5]
    a_par = [j for j, m in enumerate(ckpt.masks["greedy"]["a2r"].tolist()) if m > 0.5]
    labels = [r["SeriesLines:names"] for r in replayed["/contribution/ep0"] if r["_static"]]
    assert labels == [[ckpt.obs_labels[i] for i in s_par] + [ckpt.act_labels[j] for j in a_par]]
    contrib = vector_series(replayed["/contribution/ep0"])
    assert len(contrib) == STEPS and all(len(v) == len(s_par) + len(a_par) for _, v in contrib)
    agent, rows = _reference_rollout(ckpt)  # the values: gradient x input on the same steps
    obs, act, nxt = (np.array([getattr(r, k) for r in rows], np.float32) for k in ("obs", "action", "next_obs"))
    a_s, a_a = attributions(agent, obs, act, nxt)
    np.testing.assert_allclose([v for _, v in contrib], np.concatenate([a_s[:, s_par], a_a[:, a_par]], axis=1),
                               rtol=1e-4, atol=1e-6)
    assert scalar_series(replayed["/summary/return"], "episode")[0][0] == 0


def test_several_episodes_do_not_overwrite_each_other_and_scene3d_skips_images(cheetah, tmp_path):
    rrd = tmp_path / "s.rrd"
    assert main(["replay", str(cheetah), "--save", str(rrd), "--episodes", "2", "--max-steps", "10",
                 "--scene3d"]) == 0
    ents = read_rrd(rrd)
    assert [t for t, _ in scalar_series(ents["/reward/ep0/grounded"])] == list(range(10))
    assert [t for t, _ in scalar_series(ents["/reward/ep1/grounded"])] == list(range(10, 20))
    assert "/camera" not in ents
    bodies = [k for k, rows in ents.items() if k.startswith("/scene/")
              and any("Transform3D:translation" in r and not r["_static"] for r in rows)]
    assert bodies and all(sum(1 for r in ents[b] if not r["_static"]) == 20 for b in bodies)
    assert any(any("Capsules3D:lengths" in r for r in rows) for k, rows in ents.items() if k.startswith("/scene/"))


def test_figure_a1_data_is_deterministic_for_a_seed(cheetah, tmp_path):
    ckpt = load_checkpoint(cheetah)
    a, b = episode(ckpt, seed=5, max_steps=40), episode(ckpt, seed=5, max_steps=40)
    np.testing.assert_array_equal(a.grounded, b.grounded)
    np.testing.assert_array_equal(a.redistributed, b.redistributed)
    out1, out2 = tmp_path / "a.json", tmp_path / "b.json"
    for out in (out1, out2):
        assert main(["figure", str(cheetah), "-o", str(out), "--seed", "5", "--max-steps", "40"]) == 0
    assert out1.read_text() == out2.read_text()
    d = json.loads(out1.read_text())
    assert d["grounded"] == pytest.approx(a.grounded.tolist()) and len(d["redistributed"]) == 40
    html = tmp_path / "f.html"
    assert main(["figure", str(cheetah), "-o", str(html), "--max-steps", "20"]) == 0
    assert "redistributed" in html.read_text()


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("extra, message", [
    (["--env", "Hopper-v5"],
     "was trained on 'HalfCheetah-v5' (17 observation / 6 action dims) but 'Hopper-v5' has 11 / 3"),
    (["--env", "nosuchmodule:Nope-v0"], "not installed"),
    (["--episodes", "0"], "--episodes must be in 1..10000"),
    (["--jpeg-quality", "0"], "--jpeg-quality"),
])
def test_replay_refusals(cheetah, tmp_path, capsys, extra, message):
    assert main(["replay", str(cheetah), "--save", str(tmp_path / "x.rrd"), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "x.rrd").exists()  # nothing written for a refused replay


def test_replay_refuses_missing_and_invalid_checkpoints_and_a_silent_viewer(tmp_path, capsys, cheetah):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["replay", str(tmp_path / "none.pt")]) == 2
    assert main(["replay", str(bad)]) == 2
    assert main(["replay", str(cheetah), "--connect", f"rerun+http://127.0.0.1:{_free_port()}/proxy"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert "no such file" in err[0] and "bad.pt" in err[1] and "nothing answers" in err[2]


def test_no_renderer_says_to_set_mujoco_gl(cheetah, tmp_path):
    env = {**os.environ, "MUJOCO_GL": "nonsense"}
    r = subprocess.run([sys.executable, "-m", "grd_viz.cli", "replay", str(cheetah), "--save", str(tmp_path / "x.rrd")],
                       env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "MUJOCO_GL" in r.stderr and "Traceback" not in r.stderr


def test_an_env_without_frames_replays_rewards_only(tmp_checkpoint_syn, tmp_path, capsys):
    rrd = tmp_path / "c.rrd"
    assert main(["replay", str(tmp_checkpoint_syn), "--save", str(rrd)]) == 0
    assert "renders no frames" in capsys.readouterr().err
    ents = read_rrd(rrd)
    assert "/camera" not in ents and len(scalar_series(ents["/reward/ep0/redistributed"])) == 50
    assert main(["replay", str(tmp_checkpoint_syn), "--save", str(rrd), "--width", "100"]) == 2
    assert "use --no-render" in capsys.readouterr().err


@pytest.fixture
def tmp_checkpoint_syn(tiny_checkpoint):
    return tiny_checkpoint


def _listening_addresses(port: int) -> set[str]:
    """Local addresses listening on ``port`` (from /proc/net/tcp: state 0A = LISTEN)."""
    out = set()
    for line in open("/proc/net/tcp").read().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if state == "0A" and int(p, 16) == port:
            out.add(".".join(str(int(addr[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return out


def test_serve_binds_localhost_and_keeps_serving_until_ctrl_c(tiny_checkpoint):
    import signal
    import time

    from grd_viz.view.rerun_io import _wait_listening

    port, web = _free_port(), _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "grd_viz.cli", "replay", str(tiny_checkpoint), "--serve", "--port",
                             str(port), "--web-port", str(web), "--no-render"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_listening("127.0.0.1", web, 60), "the web viewer never listened"
        deadline = time.time() + 60
        while time.time() < deadline and proc.poll() is None:
            time.sleep(0.5)
            if _listening_addresses(port) and _listening_addresses(web):
                break
        assert _listening_addresses(port) == {"127.0.0.1"} and _listening_addresses(web) == {"127.0.0.1"}
        time.sleep(3)
        assert proc.poll() is None  # the replay is done, the server stays up for the viewer
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 0 and "serving the recording at http://127.0.0.1:" in err
        assert not _listening_addresses(port)  # the server went with it
    finally:
        proc.kill()


def test_the_camera_follows_the_agent(cheetah):
    """HalfCheetah-v5's default camera stays put (the agent runs out of the frame); replays render
    with mujoco.Renderer through a camera that tracks the root body."""
    import mujoco

    from grd_viz.view.rollout import MujocoFrames, close_env

    ckpt = load_checkpoint(cheetah)
    env = open_env(ckpt, render=True, width=64, height=48)
    try:
        frames = env.grd_viz_frames
        assert isinstance(frames, MujocoFrames) and frames().shape == (48, 64, 3)
        assert frames.cam.type == mujoco.mjtCamera.mjCAMERA_TRACKING and frames.cam.trackbodyid == 1
        assert frames.cam.distance == 4.0  # the env's own default camera distance
    finally:
        close_env(env)


def test_the_floor_is_drawn_under_an_agent_that_ran_past_its_edge(cheetah):
    """HalfCheetah's floor is drawn 40 m wide; a 200k policy is 170 m out by step 500. The frame
    there must still show the checkered floor (and, without the floor following, it would not)."""
    import mujoco

    from grd_viz.view.rollout import close_env

    env = open_env(load_checkpoint(cheetah), render=True, width=64, height=48)
    try:
        frames, data = env.grd_viz_frames, env.unwrapped.data
        env.reset(seed=0)
        data.qpos[0] = 170.0
        mujoco.mj_forward(env.unwrapped.model, data)
        bright = lambda img: float((img.mean(axis=2) > 150).mean())  # noqa: E731  (the light squares)
        with_floor = bright(frames())
        planes, frames.planes = frames.planes, {}
        without = bright(frames())
        frames.planes = planes
        assert with_floor > 0.2 and without < 0.02, (with_floor, without)
        assert data.qpos[0] == 170.0  # drawing moved nothing in the simulation
    finally:
        close_env(env)


@pytest.fixture(scope="module")
def rrd_syn(tmp_path_factory):
    """A short RRD run on the synthetic env: a second reward model for the same episodes."""
    return train(tiny_config(tmp_path_factory.mktemp("rrd"), method="rrd", steps=300, eval_every=300,
                             checkpoint_every=300))


def test_replay_and_figure_draw_another_methods_reward_on_the_same_episode(tiny_checkpoint, rrd_syn, tmp_path):
    rrd = tmp_path / "cmp.rrd"
    assert main(["replay", str(tiny_checkpoint), "--compare", str(rrd_syn), "--save", str(rrd), "--seed", "2"]) == 0
    ents = read_rrd(rrd)
    data = episode(load_checkpoint(tiny_checkpoint), 2)
    want = load_checkpoint(rrd_syn).agent().predicted_reward(data.obs, data.action, data.next_obs)
    got = [v for _, v in scalar_series(ents["/reward/ep0/redistributed_rrd_s0"])]
    assert got == pytest.approx(want.tolist(), rel=1e-5, abs=1e-6)   # RRD's r~ on GRD's episode, step by step
    out = tmp_path / "a1.json"
    assert main(["figure", str(tiny_checkpoint), "--compare", str(rrd_syn), "--seed", "2", "-o", str(out)]) == 0
    fig = json.loads(out.read_text())
    assert fig["compare"]["rrd (seed 0)"] == pytest.approx(want.tolist(), rel=1e-5, abs=1e-6)
    assert fig["redistributed"] == pytest.approx(data.redistributed.tolist())


def test_compare_refuses_a_checkpoint_of_another_env(tiny_checkpoint, cheetah, tmp_path, capsys):
    for cmd in (["replay", str(tiny_checkpoint), "--save", str(tmp_path / "x.rrd")],
                ["figure", str(tiny_checkpoint), "-o", str(tmp_path / "x.json")]):
        assert main([*cmd, "--compare", str(cheetah)]) == 2
        err = capsys.readouterr().err
        assert "--compare" in err and "HalfCheetah" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.rrd").exists() and not (tmp_path / "x.json").exists()


def test_replay_shows_a_progress_bar_unless_told_not_to(tiny_checkpoint, tmp_path):
    base = [sys.executable, "-m", "grd_viz.cli", "replay", str(tiny_checkpoint), "--no-render", "--max-steps", "20"]
    r = subprocess.run([*base, "--save", str(tmp_path / "a.rrd")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "replay:" in r.stderr and "/20 [" in r.stderr, r.stderr  # total: the cut episode
    r = subprocess.run([*base, "--save", str(tmp_path / "b.rrd"), "--no-progress"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0 and "replay:" not in r.stderr


def test_a_video_of_the_episode_with_its_rewards_under_each_frame(tmp_path):
    """--video: one frame per rendered step, each the MuJoCo frame above the rewards' strip."""
    import imageio.v2 as iio

    from grd_viz.cli import main

    video = tmp_path / "ep.mp4"
    assert main(["replay", "--max-steps", "30", "--no-progress", "--save", str(tmp_path / "r.rrd"),
                 "--video", str(video)]) == 0
    r = iio.get_reader(str(video))
    assert r.count_frames() == 30
    frame = r.get_data(0)
    assert frame.shape[1] == 320 and frame.shape[0] > 240  # the strip under the frame
    strip = frame[260:, :, :].astype(int)
    assert ((strip[..., 0] > 180) & (strip[..., 1] < 130)).any()  # the red r~ line is drawn
    assert main(["replay", "--max-steps", "5", "--no-render", "--video", str(tmp_path / "x.mp4")]) == 2
    assert main(["replay", "--max-steps", "5", "--video", str(tmp_path / "x.avi")]) == 2
