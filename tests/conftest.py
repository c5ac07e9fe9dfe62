import os

os.environ.setdefault("MUJOCO_GL", "egl")

import shutil  # noqa: E402
import signal  # noqa: E402

import pytest  # noqa: E402

from grd_viz.config import TrainConfig  # noqa: E402

# A shell without job control starts background commands with SIGINT ignored, and an ignored signal
# stays ignored in every process started from them: the Ctrl-C tests' CLIs would never see theirs.
# A handler here is reset to the default in each child at exec.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

SYN = "grd_viz/CausalChain-v0"


def tiny_config(tmp_path, **kw) -> TrainConfig:
    """A run of a few hundred steps on the synthetic env with small networks."""
    base = dict(env=SYN, steps=400, warmup_steps=100, eval_every=200, eval_episodes=2, checkpoint_every=200,
                log_every=100, hidden=32, batch_size=64, out=str(tmp_path / "run"), progress=False, threads=1,
                compile=False)
    base.update(kw)
    return TrainConfig(**base)


def chain_config(tmp_path, seed: int = 0) -> TrainConfig:
    """CausalChain, 5000 steps (100 episodes), evaluated (and its evidence taken) at 2500 and 5000."""
    return tiny_config(tmp_path, steps=5000, warmup_steps=1000, eval_every=2500, checkpoint_every=2500, hidden=64,
                       batch_size=128, causal_lr=5e-3, seed=seed)


@pytest.fixture(scope="session")
def chain_run(tmp_path_factory):
    """The checkpoint of :func:`chain_config`'s run (seed 0), shared by the tests of what a short run
    recovers and of its evidence; none of them writes into its folder."""
    from grd_viz.learn.trainer import train

    return train(chain_config(tmp_path_factory.mktemp("chain")))


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory):
    """A checkpoint written by a short real training run (shared by read-only tests)."""
    from grd_viz.learn.trainer import train

    return train(tiny_config(tmp_path_factory.mktemp("tiny")))


REQUIRE_BROWSER = "GRD_VIZ_REQUIRE_BROWSER"  # "1" (CI): a missing chromium fails these tests instead


@pytest.fixture
def chromium() -> str:
    """The path of Debian's chromium, for the tests that drive a real browser (static export,
    the dashboard in a page). Without one they skip, saying how to get it; under
    GRD_VIZ_REQUIRE_BROWSER=1 (what .ci/run sets) they fail instead."""
    path = next((c for c in ("/usr/bin/chromium", shutil.which("chromium") or "") if c and os.path.exists(c)), None)
    if path is None:
        why = "needs Debian's chromium: apt-get install chromium"
        if os.environ.get(REQUIRE_BROWSER) == "1":
            pytest.fail(f"{why} ({REQUIRE_BROWSER}=1)")
        pytest.skip(why)
    return path
