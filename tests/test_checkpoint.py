import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
import torch

from grd_viz.errors import CheckpointError
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.store.checkpoint import FORMAT_VERSION, save_atomic


def _raw(path):
    return torch.load(path, weights_only=True)


def test_round_trip_rebuilds_identical_models(tiny_checkpoint):
    ckpt = load_checkpoint(tiny_checkpoint)
    assert ckpt.step == 400 and ckpt.method == "grd" and ckpt.env.id == "grd_viz/CausalChain-v0"
    assert ckpt.obs_labels == [f"x{i}" for i in range(6)]
    a1, a2 = ckpt.agent(), load_checkpoint(tiny_checkpoint).agent()
    obs = np.random.default_rng(0).normal(size=(5, 6)).astype(np.float32)
    act = np.random.default_rng(1).uniform(-1, 1, size=(5, 3)).astype(np.float32)
    for o in obs:
        assert np.array_equal(a1.act(o, deterministic=True), a2.act(o, deterministic=True))
    assert np.array_equal(a1.predicted_reward(obs, act, obs), a2.predicted_reward(obs, act, obs))
    # the stored greedy masks and compact state are what the rebuilt model computes
    g = a1.redistributor.masks()["greedy"]
    for k, v in ckpt.masks["greedy"].items():
        assert torch.equal(v, g[k])
    assert torch.equal(ckpt.masks["compact"], a1.policy_mask)


def test_contents_are_plain_and_complete(tiny_checkpoint):
    d = _raw(tiny_checkpoint)
    assert d["format_version"] == FORMAT_VERSION
    assert set(d["versions"]) >= {"grd_viz", "torch", "gymnasium", "mujoco"}
    assert d["config"]["env"] == "grd_viz/CausalChain-v0" and d["config"]["steps"] == 400
    assert d["env"]["obs_dim"] == 6 and d["env"]["act_dim"] == 3
    assert d["history"]["step"].tolist() == [200, 400]
    assert d["history"]["probs"]["s2r"].shape == (2, 6) and d["history"]["probs"]["s2s"].shape == (2, 6, 6)
    assert set(d["optimizers"]) == {"model", "actor", "critic", "alpha"}
    assert set(d["masks"]) == {"logits", "probs", "greedy", "compact"}


def _write_variant(tmp_path, tiny_checkpoint, change):
    """A checkpoint changed by ``change`` and sealed again (as a faulty writer would leave it: the
    digest is right, the content is not)."""
    from grd_viz.store.checkpoint import seal

    d = _raw(tiny_checkpoint)
    change(d)
    if d.get("format_version") == FORMAT_VERSION:
        seal(d)
    p = tmp_path / "variant.pt"
    torch.save(d, p)
    return p


def _refused(path, words):
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(path)
    msg = str(e.value)
    assert str(path) in msg and words in msg and "\n" not in msg
    return msg


def test_refuses_missing_garbage_truncated_and_foreign(tmp_path, tiny_checkpoint):
    _refused(tmp_path / "nope.pt", "no such file")
    _refused(tmp_path, "not a file")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(os.urandom(3000))
    _refused(garbage, "")
    data = tiny_checkpoint.read_bytes()
    cut = tmp_path / "truncated.pt"
    cut.write_bytes(data[: len(data) // 2])
    _refused(cut, "truncated")
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, foreign)
    _refused(foreign, "not a grd-viz checkpoint")


def test_refuses_newer_or_unknown_format_and_bad_shapes(tmp_path, tiny_checkpoint):
    p = _write_variant(tmp_path, tiny_checkpoint, lambda d: d.update(format_version=FORMAT_VERSION + 1))
    _refused(p, "newer grd-viz")
    p = _write_variant(tmp_path, tiny_checkpoint, lambda d: d.update(format_version="one"))
    _refused(p, "unknown format version")
    p = _write_variant(tmp_path, tiny_checkpoint, lambda d: d.pop("models"))
    _refused(p, "missing models")
    p = _write_variant(tmp_path, tiny_checkpoint, lambda d: d["config"].update(hidden=16))
    _refused(p, "do not match its config")
    p = _write_variant(tmp_path, tiny_checkpoint, lambda d: d["masks"]["probs"].update(s2r=torch.zeros(7)))
    _refused(p, "mask probs/s2r has shape (7,)")
    p = _write_variant(tmp_path, tiny_checkpoint, lambda d: d["config"].update(bogus_field=1))
    _refused(p, "invalid config")


class _Evil:
    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (os.system, (f"touch {self.target}",))


def test_malicious_pickle_never_runs(tmp_path, tiny_checkpoint):
    marker = tmp_path / "pwned"
    # a real checkpoint with one poisoned entry, saved through torch.save (zip format)
    d = _raw(tiny_checkpoint)
    d["config"]["note"] = _Evil(marker)
    p = tmp_path / "evil.pt"
    torch.save(d, p)
    _refused(p, "could run code")
    # and a bare legacy pickle
    p2 = tmp_path / "evil2.pt"
    p2.write_bytes(pickle.dumps(_Evil(marker)))
    _refused(p2, "")
    assert not marker.exists()
    # the same file does run code when loaded unsafely: the test is not vacuous
    subprocess.run([sys.executable, "-c", f"import pickle; pickle.load(open({str(p2)!r}, 'rb'))"], check=False)
    assert marker.exists()


def test_atomic_write_keeps_the_previous_checkpoint(tmp_path, tiny_checkpoint, monkeypatch):
    target = tmp_path / "checkpoint.pt"
    save_atomic(_raw(tiny_checkpoint), target)
    before = target.read_bytes()

    def dying_save(obj, f, *a, **k):
        f.write(b"partial bytes")
        raise KeyboardInterrupt  # killed mid-write

    monkeypatch.setattr(torch, "save", dying_save)
    with pytest.raises(KeyboardInterrupt):
        save_atomic({"anything": 1}, target)
    assert target.read_bytes() == before
    assert load_checkpoint(target).step == 400


def test_the_history_keeps_each_evaluations_greedy_masks_and_policy_mask(tmp_path):
    """The graph "as it was" at an evaluation is that moment's greedy masks, not P >= 0.5 of the
    float16 P(edge); and a run that feeds SAC the whole state says so (c^{s->pi} all ones)."""
    import numpy as np

    from grd_viz.learn.trainer import train
    from grd_viz.view.graph import MaskSet

    from .conftest import tiny_config

    for compact in (True, False):
        ckpt = load_checkpoint(train(tiny_config(tmp_path / str(compact), compact_policy_state=compact)))
        h = ckpt.history
        assert h.step.tolist() == [200, 400] and h.compact.shape == (2, 6)
        last = MaskSet.from_checkpoint(ckpt, history_index=1)  # the evaluation at the checkpoint's step
        for k in ("s2r", "a2r", "s2s", "a2s"):
            assert h.greedy[k].dtype == torch.uint8 and h.greedy[k].shape[0] == 2
            assert np.array_equal(last.greedy[k], ckpt.masks["greedy"][k].numpy())
        if compact:
            assert np.array_equal(last.compact, ckpt.masks["compact"].numpy())
        else:
            assert ckpt.masks["compact"].tolist() == [1.0] * 6 and h.compact.tolist() == [[1] * 6] * 2
            assert MaskSet.from_checkpoint(ckpt).compact.tolist() == [1.0] * 6


def test_a_damaged_checkpoint_is_refused_by_its_digest(tmp_path, tiny_checkpoint):
    """Flipped bits that torch still loads (a weight, a count) do not match the stored digest."""
    d = _raw(tiny_checkpoint)
    assert d["format_version"] == 2 and d["digest"].startswith("sha256:")
    w = d["models"]["sac"]["actor.net.0.weight"] if "actor.net.0.weight" in d["models"]["sac"] else \
        next(v for v in d["models"]["sac"].values() if torch.is_tensor(v) and v.is_floating_point())
    w.view(-1)[3] = -w.view(-1)[3]  # one weight changed, as a flipped sign bit would
    torch.save(d, tmp_path / "damaged.pt")
    _refused(tmp_path / "damaged.pt", "is damaged: its content does not match its digest")
    d = _raw(tiny_checkpoint)
    d["counters"]["step"] += 1
    torch.save(d, tmp_path / "count.pt")
    _refused(tmp_path / "count.pt", "is damaged")
    d = _raw(tiny_checkpoint)
    d.pop("digest")
    torch.save(d, tmp_path / "nodigest.pt")
    _refused(tmp_path / "nodigest.pt", "missing its digest")


def test_bytes_flipped_in_the_file_never_load_as_valid(tmp_path, tiny_checkpoint):
    """The probe of the issue: copies with 50 random bytes XORed with 0xFF, each refused in one line."""
    raw = tiny_checkpoint.read_bytes()
    rng = np.random.default_rng(0)
    for i in range(20):
        b = bytearray(raw)
        for j in rng.choice(len(b), 50, replace=False):
            b[j] ^= 0xFF
        p = tmp_path / f"flip{i}.pt"
        p.write_bytes(bytes(b))
        with pytest.raises(CheckpointError) as e:
            load_checkpoint(p)
        assert "\n" not in str(e.value)


def test_a_format_1_checkpoint_loads_in_this_versions_shape(tmp_path, tiny_checkpoint):
    """Format 1 had no digest, its configs may predate sparsity_scale, and its history may predate
    the greedy masks, c^{s->pi} and the evidence: one migration at read time gives every reader
    the shape this version writes, and the config it was trained with."""
    from grd_viz.config import SYNTHETIC_SPARSITY
    from grd_viz.store.checkpoint import migrate, read_checkpoint

    d = _raw(tiny_checkpoint)
    d["format_version"] = 1
    for k in ("digest", "created", "evidence"):
        d.pop(k)
    for k in ("greedy", "compact", "evidence"):
        d["history"].pop(k)
    d["masks"].pop("compact")
    d["config"].pop("sparsity_scale")
    p = tmp_path / "v1" / "checkpoint.pt"
    p.parent.mkdir()
    torch.save(d, p)
    old = load_checkpoint(p)
    assert old.format_version == 1
    assert old.config.sparsity_scale == "none" and old.config.sparsity == SYNTHETIC_SPARSITY
    assert old.created is None and old.evidence is None and old.history.greedy == {} and old.history.compact is None
    shape = read_checkpoint(p).data
    current = migrate(_raw(tiny_checkpoint), FORMAT_VERSION)
    assert set(shape) | {"digest"} == set(current) and set(shape["history"]) == set(current["history"])
    assert old.reward_edges() and old.reward_parents() == load_checkpoint(tiny_checkpoint).reward_parents()


def test_the_shipped_checkpoints_carry_their_digest_and_a_damaged_file_is_listed_unreadable(tmp_path):
    import shutil

    from grd_viz.store.checkpoint import content_digest
    from grd_viz.store.shipped import MODELS_DIR
    from grd_viz.view import catalog

    shipped = sorted(MODELS_DIR.glob("*/checkpoint.pt"))
    assert len(shipped) >= 3
    for p in shipped:
        d = _raw(p)
        assert d["format_version"] == FORMAT_VERSION and d["digest"] == content_digest(d), p
    shutil.copy(shipped[0], tmp_path / "good.pt")
    d = _raw(shipped[0])
    d["counters"]["episodes"] += 1
    torch.save(d, tmp_path / "bad.pt")
    rows = {r.path.split("/")[-1]: r for r in catalog.scan(tmp_path)}
    assert rows["good.pt"].error is None and "damaged" in rows["bad.pt"].error
