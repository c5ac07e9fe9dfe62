from pathlib import Path

import pytest

from grd_viz.causal import structure_scores
from grd_viz.checkpoint import load_checkpoint
from grd_viz.shipped import MODELS_DIR, default_checkpoint

SHIPPED = sorted(MODELS_DIR.glob("**/checkpoint.pt"))


def test_there_is_a_default_model():
    assert default_checkpoint().exists()


@pytest.mark.parametrize("path", SHIPPED, ids=[str(p.relative_to(MODELS_DIR)) for p in SHIPPED])
def test_every_shipped_checkpoint_loads_and_is_small(path: Path):
    ckpt = load_checkpoint(path)
    assert path.stat().st_size < 20 * 2 ** 20
    assert (path.parent / "metrics.jsonl").exists()
    if ckpt.env.true_masks is not None:  # the synthetic model shows the true structure
        learned = {k: v.numpy() for k, v in ckpt.masks["greedy"].items()}
        scores = structure_scores(learned, ckpt.env.true_masks)
        assert all(scores[k]["f1"] >= 0.9 for k in ("s2r", "a2r", "s2s")), scores


CHEETAH = MODELS_DIR / "HalfCheetah-grd-s0" / "checkpoint.pt"


@pytest.mark.skipif(not CHEETAH.exists(), reason="no shipped HalfCheetah model in this checkout")
def test_the_shipped_halfcheetah_model_replays(tmp_path):
    from grd_viz.cli import main

    from .rrd_util import read_rrd, scalar_series

    rrd = tmp_path / "r.rrd"
    assert main(["replay", str(CHEETAH), "--save", str(rrd), "--max-steps", "5", "--width", "64", "--height", "48"]) == 0
    ents = read_rrd(rrd)
    assert len(scalar_series(ents["/reward/ep0/redistributed"])) == 5
    assert sum(1 for r in ents["/camera"] if not r["_static"]) == 5
