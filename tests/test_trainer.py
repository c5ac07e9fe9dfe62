import json
import os
import signal

import pytest
import torch

from grd_viz.errors import GrdVizError
from grd_viz.learn.runstate import load_checkpoint
from grd_viz.learn.trainer import Interrupted, train
from grd_viz.store import runfolder

from .conftest import tiny_config


def _state(path):
    return torch.load(path, weights_only=True)


def _flat(sd, prefix=""):
    out = {}
    for k, v in sd.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        elif torch.is_tensor(v):
            out[prefix + k] = v
    return out


def test_metrics_jsonl_has_train_eval_and_episode_lines(tiny_checkpoint):
    lines = [json.loads(l) for l in (tiny_checkpoint.parent / "metrics.jsonl").read_text().splitlines()]
    kinds = {l["kind"] for l in lines}
    assert kinds == {"train", "eval", "episode"}
    evals = [l for l in lines if l["kind"] == "eval"]
    assert [e["step"] for e in evals] == [200, 400]
    assert all({"eval_return", "reward_corr", "reward_mse"} <= set(e) for e in evals)
    trains = [l for l in lines if l["kind"] == "train" and "loss/rew" in l]
    assert trains and {"loss/rew", "loss/dyn", "loss/sp", "loss/critic", "loss/actor", "sps",
                        "kept/s2r", "loss/sp_s2s_diag"} <= set(trains[-1])
    episodes = [l for l in lines if l["kind"] == "episode"]
    assert len(episodes) == 8 and all(e["length"] == 50 for e in episodes)


def test_a_train_line_holds_the_mean_of_its_interval_s_update_metrics(tmp_path, monkeypatch):
    """The updates' metrics are kept and summed a batch at a time (``FOLD_EVERY``): each 'train'
    line still holds, for every metric, the mean over the updates of its interval, a metric that
    some updates lack counted over them all."""
    from grd_viz.learn import trainer as trainer_module
    from grd_viz.learn.agent import Agent

    monkeypatch.setattr(trainer_module, "FOLD_EVERY", 7)  # folds inside each interval and across its end
    seen: list[tuple[int, dict]] = []
    update = Agent.update

    def recorded(self, buffer, rng):
        m = update(self, buffer, rng)
        if len(seen) % 3 == 0:
            m["extra"] = torch.tensor(float(len(seen)))
        seen.append((len(seen), {k: float(v) for k, v in m.items()}))
        return m

    monkeypatch.setattr(Agent, "update", recorded)
    train(tiny_config(tmp_path, method="sac-dense", steps=300, eval_every=300))
    lines = [json.loads(l) for l in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    trains = [l for l in lines if l["kind"] == "train" and l["updates"] > 0]
    assert len(trains) >= 2 and trains[-1]["updates"] == len(seen) > 150
    done = 0
    for line in trains:
        part = [m for _, m in seen[done:line["updates"]]]
        done = line["updates"]
        for k in ("loss/critic", "sac/q", "reward/pred_mean", "extra"):
            want = sum(m.get(k, 0.0) for m in part) / len(part)
            assert line[k] == pytest.approx(want, rel=1e-5, abs=1e-6), k


def test_same_seed_same_checkpoint(tmp_path):
    a = train(tiny_config(tmp_path / "a", steps=300, eval_every=300))
    b = train(tiny_config(tmp_path / "b", steps=300, eval_every=300))
    fa, fb = _flat(_state(a)["models"]), _flat(_state(b)["models"])
    assert fa.keys() == fb.keys()
    assert all(torch.equal(fa[k], fb[k]) for k in fa)
    c = train(tiny_config(tmp_path / "c", steps=300, eval_every=300, seed=1))
    fc = _flat(_state(c)["models"])
    assert not all(torch.equal(fa[k], fc[k]) for k in fa)


def test_resume_matches_an_uninterrupted_run(tmp_path):
    full = train(tiny_config(tmp_path / "full", steps=400))
    half = train(tiny_config(tmp_path / "half", steps=200))
    resumed = train(tiny_config(tmp_path / "half", steps=400), resume=half)
    f, r = _state(full), _state(resumed)
    assert f["counters"] == r["counters"]
    assert f["history"]["step"].tolist() == r["history"]["step"].tolist() == [200, 400]
    ff, fr = _flat(f["models"]), _flat(r["models"])
    for k in ff:  # checkpoints on episode boundaries resume exactly
        assert torch.allclose(ff[k], fr[k], atol=1e-5), k
    lines = (tmp_path / "half" / "run" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(l)["step"] for l in lines if json.loads(l)["kind"] == "eval"] == [200, 400]


def test_resume_without_buffer_refills_and_continues(tmp_path):
    half = train(tiny_config(tmp_path, steps=200))
    runfolder.buffer_path(half.parent, 200).unlink()
    resumed = train(tiny_config(tmp_path, steps=300, eval_every=100), resume=half)
    ck = load_checkpoint(resumed)
    assert ck.step == 300 and ck.history.step.tolist() == [200, 300]


def test_resume_past_the_end_is_refused(tmp_path):
    done = train(tiny_config(tmp_path, steps=200))
    with pytest.raises(GrdVizError, match="already at step 200"):
        train(tiny_config(tmp_path, steps=200), resume=done)


def test_interrupt_writes_a_final_checkpoint(tmp_path):
    def stop_at_250(kind, record):
        if record["step"] == 250 and kind == "episode":
            raise KeyboardInterrupt

    with pytest.raises(Interrupted) as e:
        train(tiny_config(tmp_path, steps=400, log_every=50), on_event=stop_at_250)
    ck = load_checkpoint(e.value.path)
    assert ck.step == 250
    # and the run resumes from there
    ck2 = load_checkpoint(train(tiny_config(tmp_path, steps=400), resume=e.value.path))
    assert ck2.step == 400


def test_a_signal_stops_the_run_at_the_end_of_its_step(tmp_path, capsys):
    """SIGINT (Ctrl-C) or SIGTERM sets a flag: the step in flight finishes, then the checkpoint of
    that whole step is written. Nothing is raised inside the step, where library code could
    swallow a KeyboardInterrupt and let the run go on."""
    sent = []

    def signal_at_250(kind, record):
        if record["step"] == 250 and kind == "episode" and not sent:
            sent.append(kind)
            os.kill(os.getpid(), signal.SIGINT)  # handled at the next bytecode: the step goes on

    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(Interrupted) as e:
        train(tiny_config(tmp_path, steps=400, log_every=50), on_event=signal_at_250)
    assert load_checkpoint(e.value.path).step == 250
    assert "stopping after this step" in capsys.readouterr().err
    assert signal.getsignal(signal.SIGINT) is before  # restored


def test_sigterm_repeated_while_stopping_still_writes_the_checkpoint_of_the_step(tmp_path, monkeypatch):
    """A process manager or a parent's death can send SIGTERM twice: the second one, in the step
    or during the last write, neither raises nor cuts the write short."""
    from grd_viz.learn import trainer as T

    sent = []

    def signal_at_250(kind, record):
        if record["step"] == 250 and kind == "episode" and not sent:
            sent.append(kind)
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGTERM)  # the second: the stop is already on its way

    write = T._Run.write_checkpoint

    def write_under_fire(self):
        if sent:
            os.kill(os.getpid(), signal.SIGTERM)  # one more, in the middle of the last write
        return write(self)

    monkeypatch.setattr(T._Run, "write_checkpoint", write_under_fire)
    with pytest.raises(Interrupted) as e:
        train(tiny_config(tmp_path, steps=400, log_every=50), on_event=signal_at_250)
    assert load_checkpoint(e.value.path).step == 250


@pytest.mark.parametrize("compiled", [False, True])
def test_a_resume_is_exact_whatever_the_thread_count(tmp_path, compiled, capfd):
    """The numbers do not depend on the share of cores a run gets (MKL's strict reproducibility,
    the compiled updates' reductions kept serial): a run begun on 1 thread and resumed on 2 ends
    bit-identical to one that ran on 2 throughout, as the default --threads 0 lets the count move."""
    kw = dict(hidden=64, batch_size=1024, compile=compiled)  # 1024 rows: the fused oneDNN layers too
    full = train(tiny_config(tmp_path / "full", steps=400, threads=2, **kw))
    half = train(tiny_config(tmp_path / "half", steps=200, threads=1, **kw))
    resumed = train(tiny_config(tmp_path / "half", steps=400, threads=2, **kw), resume=half)
    f, r = _flat(_state(full)["models"]), _flat(_state(resumed)["models"])
    assert all(torch.equal(f[k], r[k]) for k in f), [k for k in f if not torch.equal(f[k], r[k])][:3]
    assert "torch.compile" not in capfd.readouterr().err  # compiled throughout (1024 rows included)
