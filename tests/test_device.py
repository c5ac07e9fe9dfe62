"""--device: where a run's tensors live, and that a checkpoint loads on any device.

The CPU tests run everywhere; the CUDA tests run where torch sees a GPU (bench/gpu.sh runs them
on a lent one) and are skipped elsewhere."""

import pytest
import torch

from grd_viz.config import TrainConfig
from grd_viz.errors import GrdVizError
from grd_viz.learn import devices
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.learn.trainer import train

from .conftest import tiny_config
from .test_safety import cli, one_line_error
from .test_trainer import _flat, _state

CUDA = torch.cuda.is_available()
needs_cuda = pytest.mark.skipif(not CUDA, reason="torch sees no GPU")


def _tensors(tree):
    if torch.is_tensor(tree):
        yield tree
    elif isinstance(tree, dict):
        for v in tree.values():
            yield from _tensors(v)
    elif isinstance(tree, (list, tuple)):
        for v in tree:
            yield from _tensors(v)


def test_a_device_name_resolves_and_an_unknown_one_is_refused():
    assert devices.resolve("cpu") == torch.device("cpu")
    assert devices.resolve("auto").type == ("cuda" if CUDA else "cpu")
    with pytest.raises(GrdVizError, match="--device must be one of 'auto', 'cpu', 'cuda'"):
        TrainConfig(device="gpu")


@pytest.mark.skipif(CUDA, reason="a GPU is here")
def test_device_cuda_without_a_gpu_is_refused_in_one_line_before_anything_is_written(tmp_path):
    r = cli("train", "--env", "grd_viz/CausalChain-v0", "--steps", "200", "--device", "cuda",
            "--out", str(tmp_path / "run"), "--no-progress")
    one_line_error(r, "--device cuda", "no GPU", "--device cpu")
    assert not (tmp_path / "run").exists()


@pytest.mark.skipif(CUDA, reason="a GPU is here")
def test_a_run_resumed_with_device_cuda_without_a_gpu_is_refused_and_keeps_its_checkpoint(tmp_path):
    ckpt = train(tiny_config(tmp_path, steps=200, eval_every=200))
    before = ckpt.read_bytes()
    r = cli("train", "--resume", str(ckpt), "--steps", "400", "--device", "cuda")
    one_line_error(r, "--device cuda")
    assert ckpt.read_bytes() == before


@pytest.mark.skipif(CUDA, reason="a GPU is here")
def test_a_gpu_runs_checkpoint_loads_here_and_resumes_with_device_cpu(tmp_path):
    """A checkpoint whose config says cuda (as one written on a GPU machine does): it loads and
    replays here, its resume is refused in one line that names --device cpu, and goes on with it."""
    from grd_viz.store.checkpoint import read_checkpoint, save_atomic

    ckpt = train(tiny_config(tmp_path, steps=200, eval_every=200))
    data = dict(read_checkpoint(ckpt).data)
    data["config"] = {**data["config"], "device": "cuda"}
    save_atomic(data, ckpt)
    assert load_checkpoint(ckpt).config.device == "cuda"
    r = cli("train", "--resume", str(ckpt), "--steps", "300")
    one_line_error(r, "--device cuda", "--device cpu")
    r = cli("train", "--resume", str(ckpt), "--steps", "300", "--device", "cpu", "--no-progress")
    assert r.returncode == 0, r.stderr
    resumed = load_checkpoint(ckpt)
    assert resumed.step == 300 and resumed.config.device == "cpu"


def test_a_checkpoint_holds_every_tensor_on_the_cpu(tiny_checkpoint):
    data = _state(tiny_checkpoint)
    for part in ("models", "optimizers", "masks", "history", "rng"):
        assert all(t.device.type == "cpu" for t in _tensors(data[part])), part


def test_a_batch_moves_with_all_its_tensors():
    import numpy as np

    from grd_viz.learn.buffer import ReplayBuffer

    buf = ReplayBuffer(200, 5, 3)
    rng = np.random.default_rng(0)
    for _ in range(3):
        for _t in range(10):
            buf.add(rng.normal(size=5), rng.normal(size=3), rng.normal(size=5), False, 1.0)
        buf.end_episode(10.0)
    trans = buf.sample_transitions(8, rng, False)
    traj = buf.sample_trajectories(2, rng, "mean")
    for batch in (trans, traj):
        moved = batch.to(torch.device("meta"))
        for name, v in vars(moved).items():
            if torch.is_tensor(v):
                assert v.device.type == "meta" and v.shape == getattr(batch, name).shape, name


# ------------------------------------------------------------------ on a GPU
@needs_cuda
@pytest.mark.parametrize("compiled", [False, True])
def test_a_cuda_run_trains_and_its_checkpoint_loads_on_the_cpu(tmp_path, compiled):
    ckpt = train(tiny_config(tmp_path, steps=300, eval_every=300, device="cuda", compile=compiled))
    data = _state(ckpt)
    assert data["config"]["device"] == "cuda" and "cuda" in data["rng"]
    assert all(t.device.type == "cpu" for t in _tensors(data["models"]))
    loaded = load_checkpoint(ckpt)
    assert next(loaded.agent().sac.parameters()).device.type == "cpu"
    assert all(torch.isfinite(t).all() for t in _flat(data["models"]).values())


@needs_cuda
def test_a_cuda_run_resumes_as_it_would_have_gone_on(tmp_path):
    """The GPU's generator resumes with the run: the resumed run tracks the uninterrupted one (to
    float tolerance: a few CUDA kernels, the scatter-adds of some backward passes, add in no fixed
    order)."""
    full = train(tiny_config(tmp_path / "full", steps=400, device="cuda"))
    half = train(tiny_config(tmp_path / "half", steps=200, device="cuda"))
    resumed = train(tiny_config(tmp_path / "half", steps=400, device="cuda"), resume=half)
    ff, fr = _flat(_state(full)["models"]), _flat(_state(resumed)["models"])
    assert all(torch.allclose(ff[k], fr[k], atol=1e-4) for k in ff)


@needs_cuda
def test_a_cpu_checkpoint_resumes_on_the_gpu_and_back(tmp_path):
    half = train(tiny_config(tmp_path, steps=200))
    on_gpu = train(tiny_config(tmp_path, steps=400, device="cuda"), resume=half)
    back = train(tiny_config(tmp_path, steps=600, device="cpu"), resume=on_gpu)
    assert load_checkpoint(back).step == 600


@needs_cuda
def test_the_gpu_update_matches_the_cpu_update_from_the_same_state(tmp_path):
    """One GRD + SAC update from the same weights and batch on the CPU and on the GPU: the same
    numbers up to float rounding (the same draws are not: each device has its own generator, so
    the noise is drawn on the CPU and given to both)."""
    from grd_viz.fast import sac_grads

    ckpt = load_checkpoint(train(tiny_config(tmp_path, steps=200, eval_every=200)))
    cpu = ckpt.agent(with_optimizers=True)
    gpu = ckpt.agent(with_optimizers=True)
    gpu.redistributor.to("cuda"), gpu.sac.to("cuda")
    gpu.device = torch.device("cuda")
    n, d_s, d_a = 64, ckpt.env.obs_dim, ckpt.env.act_dim
    g = torch.Generator().manual_seed(0)
    obs, nxt = torch.randn(n, d_s, generator=g), torch.randn(n, d_s, generator=g)
    act, rew = torch.rand(n, d_a, generator=g) * 2 - 1, torch.randn(n, generator=g)
    done = torch.zeros(n)
    eps = torch.randn(2 * n, d_a, generator=g)
    outs = []
    for agent, dev in ((cpu, "cpu"), (gpu, "cuda")):
        agent.sac.compiled = False
        grads = sac_grads.CRITIC_PART(agent.sac, *(x.to(dev) for x in (obs, act, rew, nxt, done, eps)))[0]
        outs.append([x.cpu() for x in grads])
    assert len(outs[0]) == len(list(cpu.sac.critic.parameters()))
    for a, b in zip(*outs):
        assert torch.allclose(a, b, rtol=1e-4, atol=1e-5)


# ------------------------------------------------------------------ sweeps
def test_a_sweep_trial_sees_the_gpus_ray_gave_it_and_none_else():
    from grd_viz.sweep.engine import trial_env

    env = {"PATH": "/bin", "CUDA_VISIBLE_DEVICES": "0,1"}  # the driver's
    assert trial_env(env, 0.0, "0,1")["CUDA_VISIBLE_DEVICES"] == ""  # no GPU share: --device auto takes the CPU
    assert trial_env(env, 0.0, None)["CUDA_VISIBLE_DEVICES"] == ""
    assert trial_env(env, 0.25, "1")["CUDA_VISIBLE_DEVICES"] == "1"  # Ray's assignment, not the driver's
    assert trial_env(env, 0.25, "1")["PATH"] == "/bin"


@pytest.mark.skipif(CUDA, reason="a GPU is here")
def test_a_sweep_asking_for_gpus_without_one_is_refused_before_anything_is_written(tmp_path):
    out = tmp_path / "sw"
    r = cli("sweep", "--envs", "grd_viz/CausalChain-v0", "--seeds", "0", "--set", "steps=200",
            "--gpus-per-trial", "0.5", "--out", str(out), "--no-progress")
    one_line_error(r, "--gpus-per-trial 0.5", "no GPU", "--gpus-per-trial 0")
    assert not out.exists()
    r = cli("sweep", "--envs", "grd_viz/CausalChain-v0", "--seeds", "0", "--gpus-per-trial", "-1", "--out", str(out))
    one_line_error(r, "--gpus-per-trial must be in [0, 64]")
    f = tmp_path / "s.toml"
    f.write_text('gpus_per_trial = "half"\n')
    one_line_error(cli("sweep", str(f), "--out", str(out)), "gpus_per_trial must be a number")
