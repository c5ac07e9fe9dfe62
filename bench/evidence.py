"""Does the evidence of a reward edge mean what it says? Held-out draws, placebos, intervals.

    python bench/evidence.py train [--runs DIR] [--jobs 1] [--only 4k|uses|12k|50k]  # the GRD runs (long)
    python bench/evidence.py score [--runs DIR] [--policies 12k|4k] [--mujoco RUN ...]
    python bench/evidence.py cost                                              # one taking on 200k steps
    python bench/evidence.py uses                   # --reward-edges learned against evidence, on the runs there are
    python bench/evidence.py masks                  # the learned s->r mask's F1 at 50k, on the runs there are
    python bench/evidence.py dev [--variants ...] [--dev-draws interaction]  # the test's forms on development draws
    python bench/evidence.py dev-features [--features 256] [--dev-seeds 0]  # a nonlinear step model, 4x
    python bench/evidence.py misses --records FILE.json ...  # the 90% intervals' coverage by reward term
    python bench/evidence.py truths [--held-out]    # the true share against richer models of the others
    python bench/evidence.py exact --sizes 1 2 4    # the held-out figures against the exact true share
    python bench/evidence.py exact --records bench/out/evidence/dev-cube.json  # a dev record's, the same
    python bench/evidence.py candidate --variants NAME --sizes 4 [--seeds 0]  # a reading, once on held-out draws

``DRAWS`` are RandomMDP structures drawn once from a fixed seed (``draws()``), before any run was
made on them: 6-12 state dims, 2-4 actions, episodes of 50-400 steps, rewards x0.1 to x10, 2-4
reward parents with parents of their own, 1-2 echo distractors, and weak quadratic or linear
action terms; ``INTERACTION_DRAWS`` (4, from their own seed) add a product of two reward parents.
Nothing was chosen on them. Each draw is trained with the README's small-env flags
(``--warmup-steps 2000 --causal-lr 5e-3``) under both forms of L_sp (``default``: relative
weights; ``authors``: their code's gated mean) for 2 seeds, to 12k steps (the folder is kept as
``<run>@12k``) and then resumed to 50k; and to 12k with ``--reward-edges evidence`` (seed 0), to
compare what the model uses (``--only uses``: those 20 runs, a draw's pair at a time;
``--only 12k-rest``: the other 12k default runs, on another core beside it).
``--only 4k`` trains the default form to 4k steps only (``<run>@4k``):
the cheap source of a learned policy to collect episodes from. Runs live under ``--runs``
(default ``runs/evidence``: buffers are large and not committed); a finished run is not run again.

``score`` takes the evidence (grd_viz.learn.evidence) on the default form's runs and reports,
pooled over the draws and seeds, per source of episodes (a 12k run's buffer; 1x, 2x and 4x the
episodes of a 12k buffer collected from a run's policy):

- the true non-parents' rate of p < 0.05, by kind (echo, child of a parent, parent of a parent,
  other), beside the structured placebos' and the shadows' rates, and their gap per run;
- the false discoveries among the edges confirmed alone, and the runs with a non-parent
  confirmed alone;
- recall of the true parents whose true share given every other input is at least twice the
  run's floor (``true_shares``), alone and group-aware;
- the coverage of the 95% intervals of that true share (0 for a non-parent);
- the agreement of the states on one episode set with its rewards scaled x0.1 and x10;
- the s->r F1 of the confirmed set beside that of the learned mask;
- the alternatives (``ALTERNATIVES``) on the same episodes.

``--mujoco RUN`` adds a MuJoCo run folder with its buffer, ``--collect-mujoco CKPT:N`` N episodes
of a MuJoCo checkpoint's policy. Writes ``bench/out/evidence/evidence.md`` and ``evidence.json``
(``evidence-4k.*`` for ``--policies 4k``).

``cost`` measures what one taking costs against the training it interrupts: 200 episodes (200k
steps) of the shipped HalfCheetah model's policy in one buffer, the evidence taken on it three
times, the median beside the time between two evaluations of that model's run (its eval_every
over the median env steps/s of its training records). Writes ``bench/out/evidence/cost.txt``.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import itertools
import json
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fidelity import SYNTHETIC, form_args  # noqa: E402

from grd_viz.errors import GrdVizError  # noqa: E402
from grd_viz.learn import dml  # noqa: E402
from grd_viz.learn.runstate import load_checkpoint  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "out" / "evidence"
ENV = "grd_viz/RandomMDP-v0"
FORMS = ("default", "authors")
#: the default form with --reward-edges evidence: phi_rew's r~ and the policy state from the confirmed edges
VARIANTS = {"evidence": ["--reward-edges", "evidence"]}
SEEDS = (0, 1)
STEPS = (12_000, 50_000)
#: a policy trained this far (2000 random steps, then 2000 of learning) is the cheap source of the
#: collected episodes: ``score --policies 4k`` collects 1x, 2x and 4x a 12k buffer's episodes from it
SHORT = 4_000
MASTER_SEED = 20261217  # the draws' one seed; fixed before any run
#: the interaction draws' seed, fixed before any run on them: the same ranges, and a product of two
#: reward parents in the reward (RandomMDP's ``interaction``), which an additive return model misses
INTERACTION_SEED = 20261219


def draws(n: int = 10, seed: int = MASTER_SEED, prefix: str = "E", first: int = 1000,
          interaction: bool = False) -> dict[str, tuple[dict, int]]:
    """name -> (RandomMDP kwargs, episode length) of ``n`` structures from ``seed``."""
    g = np.random.default_rng(seed)
    out = {}
    for k in range(n):
        kw = {"structure_seed": first + k, "state_dims": int(g.integers(6, 13)), "action_dims": int(g.integers(2, 5)),
              "reward_parents": int(g.integers(2, 5)), "distractors": int(g.integers(1, 3)),
              "reward_scale": float(f"{10 ** g.uniform(-1, 1):.3g}"), "action_terms": "mixed"}
        if interaction:
            kw["interaction"] = True
        T = int(g.choice([50, 100, 200, 300, 400]))
        out[f"{prefix}{k:02d}-d{kw['state_dims']}a{kw['action_dims']}-T{T}-x{kw['reward_scale']:g}"] = (kw, T)
    return out


DRAWS = draws()
INTERACTION_DRAWS = draws(4, INTERACTION_SEED, "I", 2000, interaction=True)
ALL_DRAWS = {**DRAWS, **INTERACTION_DRAWS}


def run_dir(runs: Path, draw: str, form: str, seed: int, steps: int) -> Path:
    base = runs / f"{draw}-{form}-s{seed}"
    tag = {STEPS[0]: "@12k", SHORT: "@4k"}.get(steps, "")
    return base.with_name(base.name + tag)


def _reached(runs: Path, steps: int):
    """Every default-form run of ALL_DRAWS at both seeds that has got to ``steps``, its checkpoint
    read once: (draw, family, seed, run folder, checkpoint)."""
    for d in ALL_DRAWS:
        family = "interaction" if d in INTERACTION_DRAWS else "plain"
        for seed in SEEDS:
            run = run_dir(runs, d, "default", seed, steps)
            ck = _checkpoint_at(run, steps)
            if ck is not None:
                yield d, family, seed, run, ck


def _checkpoint_at(run: Path, steps: int):
    """The run's checkpoint, read once, where it has got to ``steps``; else None."""
    try:
        ck = load_checkpoint(run / "checkpoint.pt") if (run / "checkpoint.pt").exists() else None
    except GrdVizError:
        return None
    return ck if ck is not None and ck.step >= steps else None


def train_one(runs: Path, draw: str, form: str, seed: int, steps: int) -> str:
    """One run to ``steps``: the 12k run from scratch, the 50k run resumed from a copy of it."""
    out = run_dir(runs, draw, form, seed, steps)
    if _checkpoint_at(out, steps) is not None:
        return "done"
    kw, T = ALL_DRAWS[draw]
    if steps in (STEPS[0], SHORT) or not (out / "checkpoint.pt").exists():
        if steps not in (STEPS[0], SHORT):  # start the long run from the 12k one
            first = run_dir(runs, draw, form, seed, STEPS[0])
            if _checkpoint_at(first, STEPS[0]) is None:
                return "waits for its 12k run"
            shutil.rmtree(out, ignore_errors=True)
            shutil.copytree(first, out, ignore=shutil.ignore_patterns("run.lock"))
            cmd = ["--resume", str(out / "checkpoint.pt"), "--steps", str(steps)]
        else:
            extra = VARIANTS[form] if form in VARIANTS else form_args(form, ENV)
            cmd = ["--env", ENV, "--env-kwargs", json.dumps(kw), "--max-episode-steps", str(T), "--seed", str(seed),
                   "--steps", str(steps), "--eval-every", "2000", "--checkpoint-every", "2000", "--eval-episodes", "2",
                   "--out", str(out), *SYNTHETIC, *extra, *(["--overwrite"] if out.exists() else []),
                   *([] if form in VARIANTS else ["--no-evidence"])]  # the evidence is taken by score, on the buffer
    else:
        cmd = ["--resume", str(out / "checkpoint.pt"), "--steps", str(steps)]
    out.mkdir(parents=True, exist_ok=True)
    with open(out.parent / f"{out.name}.log", "a") as log:
        r = subprocess.run([sys.executable, "-m", "grd_viz.cli", "train", *cmd, "--threads", "1", "--no-progress"],
                           stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    return "ok" if r.returncode == 0 else f"failed ({r.returncode}; see {out.name}.log)"


def queue(only: str | None) -> list[tuple[str, str, int, int]]:
    """Every run, the cheap ones first: 12k default (the evidence's data), 12k authors, the evidence
    variant, then 50k by seed."""
    jobs = []
    if only == "uses":  # what the model uses, draw by draw: the default beside --reward-edges evidence
        return [(d, f, 0, STEPS[0]) for d in DRAWS for f in ("default", "evidence")]
    if only == "4k":
        return [(d, "default", s, SHORT) for s in SEEDS for d in ALL_DRAWS]
    if only == "12k-rest":  # the 12k default runs that "uses" does not make, beside it on another core
        return [(d, "default", s, STEPS[0]) for s in SEEDS for d in ALL_DRAWS if s or d not in DRAWS]
    if only in (None, "12k", "12k-default"):
        jobs += [(d, "default", s, STEPS[0]) for s in SEEDS for d in ALL_DRAWS]
    if only in (None, "12k"):
        jobs += [(d, "authors", s, STEPS[0]) for s in SEEDS for d in ALL_DRAWS]
        jobs += [(d, "evidence", 0, STEPS[0]) for d in DRAWS]  # what the model uses: the evidence's edges
    if only in (None, "50k"):
        jobs += [(d, f, s, STEPS[1]) for s in SEEDS for f in FORMS for d in DRAWS]
    return jobs


def train_all(a) -> None:
    runs = Path(a.runs)
    runs.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    with ThreadPoolExecutor(a.jobs) as pool:
        futures = [(job, pool.submit(train_one, runs, *job)) for job in queue(a.only)]
        for (d, f, s, n), fut in futures:
            print(f"{d}-{f}-s{s} to {n}: {fut.result()} ({time.time() - t0:.0f} s)", flush=True)


# ---------------------------------------------------------------------------- scoring
def _terms(env, obs: np.ndarray, act: np.ndarray) -> dict[tuple[str, int], np.ndarray]:
    """Per true parent of a RandomMDP env, every term of its reward the parent enters, per step
    (its own term, its part of the interaction, an action's cost), scaled as the env scales r."""
    u = env.unwrapped
    c = u.reward_scale
    out = {}
    for w, tanh, i in zip(u._w, u._tanh, u._parents):
        out[("state", int(i))] = c * w * (np.tanh(2 * obs[:, i]) if tanh else obs[:, i])
    if u.interaction:
        a, b = u.interaction
        both = c * u._v * obs[:, a] * obs[:, b]
        for i in (a, b):
            out[("state", int(i))] = out.get(("state", int(i)), 0.0) + both
    quad = u._quad if u._mixed else np.full(act.shape[1], 0.1)
    lin = u._lin if u._mixed else np.zeros(act.shape[1])
    for k in range(act.shape[1]):
        out[("action", k)] = c * (lin[k] * act[:, k] - quad[k] * act[:, k] ** 2)
    return out


def _kinds(env) -> dict[tuple[str, int], str]:
    """Each input's kind against the truth: parent, echo (of a parent), child (of a parent),
    parent of a parent, other; every action of RandomMDP is a parent."""
    u = env.unwrapped
    A, parents, echoes = u._A, set(int(i) for i in u._parents), {int(e) for e, _ in u.echoes}
    out = {}
    for i in range(A.shape[0]):
        out[("state", i)] = ("parent" if i in parents else "echo" if i in echoes else
                             "child" if any(A[i, p] != 0 for p in parents) else
                             "parent of a parent" if any(A[p, i] != 0 for p in parents) else "other")
    out.update({("action", k): "parent" for k in range(u._B.shape[1])})
    return out


def true_shares(buf, env, more: tuple = ()) -> dict[tuple[str, int], float]:
    """Each true parent's unique share given every other input: the variance over episodes of
    its terms' episode means, less what the other inputs' step features predict of them (fitted
    on every step, the test's own features; ``more``: further families of them,
    grd_viz.learn.design.MORE), over the variance of R/T. 0 for a non-parent."""
    from grd_viz.learn.design import StepDesign, episodes_of

    ep = episodes_of(buf)
    spans = (buf.episodes[k] for k in sorted(buf.episodes))
    rows = np.concatenate([(s + np.arange(n)) % buf.capacity for s, n, _ in spans])
    terms = _terms(env, buf.obs[rows].astype(np.float64), buf.act[rows].astype(np.float64))
    keys = list(terms)
    design = StepDesign(ep, np.zeros(ep.n_episodes, np.int64), extra=np.stack([terms[k] for k in keys], 1),
                        extra_basis=1, more=more)
    target = np.array([r / n for s, n, r in (buf.episodes[k] for k in sorted(buf.episodes))])
    d_s = buf.obs_dim
    ridge = 1e-7 * np.maximum(design.var, 1e-12) * len(ep.z)
    out = {}
    for i, (kind, idx) in enumerate(keys):
        j = idx if kind == "state" else d_s + idx
        pred = np.setdiff1d(np.arange(design.P), design.block(j))
        beta = np.linalg.solve(design.Gsum[np.ix_(pred, pred)] + np.diag(ridge[pred]), design.Csum[pred, i])
        resid = design.Mx[:, i] - design.M[:, pred] @ beta
        out[(kind, idx)] = float(np.var(resid) / max(np.var(target), 1e-300))
    return out


def exact_shares(buf, env, bench: dict | None = None) -> dict[tuple[str, int], float]:
    """Each true state parent's unique share given every other input, exactly: its terms' episode
    means less their conditional mean given the other dims' whole trajectories and every action
    (the Gaussian law of RandomMDPEnv.states_given_others; a tanh term's mean by Gauss-Hermite,
    an interaction's as the partner's value times the parent's mean), their variance over
    episodes over that of R/T. Exact only where the actions do not read the episode's states
    (replayed); an action's share stays the bench's (``bench``, or ``true_shares``): the replayed
    actions' own law is not Gaussian."""
    u = env.unwrapped
    c, keys = u.reward_scale, sorted(buf.episodes)
    spans = [buf.episodes[k] for k in keys]
    target = np.array([r / n for _, n, r in spans])
    means = {("state", int(i)): np.zeros(len(spans)) for i in u._parents}
    nodes, weights = np.polynomial.hermite_e.hermegauss(48)
    weights = weights / weights.sum()
    for T in sorted({n for _, n, _ in spans}):
        idx = [e for e, (_, n, _) in enumerate(spans) if n == T]
        rows = np.stack([(spans[e][0] + np.arange(T)) % buf.capacity for e in idx])
        obs, act = buf.obs[rows].astype(np.float64), buf.act[rows].astype(np.float64)
        law = u.states_given_others(obs, act, u._parents)
        for w, tanh, i in zip(u._w, u._tanh, u._parents):
            mu, var = law[int(i)]
            x = obs[:, :, i]
            if tanh:
                own = np.tanh(2 * x) - np.tanh(2 * (mu[..., None] + np.sqrt(var)[:, None] * nodes)) @ weights
            else:
                own = x - mu
            gap = c * w * own
            if u.interaction and i in u.interaction:
                partner = u.interaction[1] if i == u.interaction[0] else u.interaction[0]
                gap = gap + c * u._v * obs[:, :, partner] * (x - mu)
            means[("state", int(i))][idx] = gap.mean(1)
    out = {key: float(np.var(m) / max(np.var(target), 1e-300)) for key, m in means.items()}
    bench = true_shares(buf, env) if bench is None else bench
    out.update({key: v for key, v in bench.items() if key[0] == "action"})
    return out


def _f1(pred: np.ndarray, true: np.ndarray) -> float:
    tp = float(np.sum(pred * true))
    fp, fn = float(np.sum(pred * (1 - true))), float(np.sum((1 - pred) * true))
    return 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 1.0


def _env_of(ck):
    from grd_viz.envs.make import make_env

    return make_env(ck.env.id, ck.env.kwargs, ck.env.max_episode_steps)


def score_buffer(ck, buf, label: str, seed: int, settings=None, scale_check: bool = False, truth: bool = True,
                 level90: bool = False) -> dict:
    """The evidence on one buffer against its env's truth: every edge with its kind, true share,
    state, interval and group; the run's placebo rates; what the masks keep. ``level90``: each
    edge's 90% interval too (``low90``, ``high90``), from the same test at that level."""
    from grd_viz.learn import evidence

    t0 = time.perf_counter()
    ev = evidence.take(buf, (ck.obs_labels, ck.act_labels), ck.step, seed, settings)
    seconds = time.perf_counter() - t0
    env = _env_of(ck) if truth else None
    shares = true_shares(buf, env) if truth else {}
    kinds = _kinds(env) if truth else {}
    keep = {"state": ck.masks["greedy"]["s2r"].numpy(), "action": ck.masks["greedy"]["a2r"].numpy()}
    edges = [{"kind": e.kind, "index": e.index, "label": e.label, "true": kinds.get((e.kind, e.index)) == "parent",
              "type": kinds.get((e.kind, e.index), ""), "state": e.state, "p": e.p, "effect": e.effect, "low": e.low,
              "high": e.high, "true_share": shares.get((e.kind, e.index), 0.0), "group": e.group,
              "group_state": e.group_state, "kept": bool(keep[e.kind][e.index] > 0.5)} for e in ev.edges]
    if level90:
        at90 = evidence.take(buf, (ck.obs_labels, ck.act_labels), ck.step, seed,
                             dataclasses.replace(settings or evidence.EvidenceSettings(), level=0.9))
        for row, e in zip(edges, at90.edges):
            row["low90"], row["high90"] = e.low, e.high
    out = {"run": label, "step": ck.step, "episodes": ev.episodes, "floor": ev.floor, "seconds": seconds,
           "settings": dict(ev.settings),
           "placebo_p": ev.placebo_p, "calibrated": ev.calibrated, "edges": edges,
           "groups": [vars(g) for g in ev.groups]}
    if truth:
        s_true = np.asarray(ck.env.true_masks["s2r"], float)
        out.update(f1_evidence=_f1(ev.decided("state"), s_true), f1_learned=_f1(keep["state"], s_true))
    if scale_check:  # the same buffer, its rewards scaled
        agree = []
        for c in (0.1, 10.0):
            scaled = copy.copy(buf)
            scaled.episodes = {k: (s0, n, r * c) for k, (s0, n, r) in buf.episodes.items()}
            other = evidence.take(scaled, (ck.obs_labels, ck.act_labels), ck.step, seed, settings)
            agree.append(float(np.mean([a.state == b.state for a, b in zip(ev.edges, other.edges)])))
        out["scale_agreement"] = agree
    return out


def _buffer_of(run: Path, ck=None):
    """The run's checkpoint (``ck`` where already read) and the buffer of its step."""
    from grd_viz.learn.buffer import ReplayBuffer
    from grd_viz.store import runfolder

    ck = ck if ck is not None else load_checkpoint(run / "checkpoint.pt")
    bpath = runfolder.buffer_for(run, ck.step)
    if bpath is None:
        raise SystemExit(f"{run}: no buffer of step {ck.step}")
    buf = ReplayBuffer(ck.config.buffer_size, ck.env.obs_dim, ck.env.act_dim)
    buf.load(bpath)
    return ck, buf


def _rows_of(results: dict, key: str, draw: str, seed: int) -> list[dict]:
    """The stored record's rows of ``key`` for one draw and seed."""
    return [r for r in results.get(key, {"rows": []})["rows"] if r["draw"] == draw and r["seed"] == seed]


def collect_seed(seed: int, k: int) -> int:
    """The env seed ``score`` collects k x a run's episodes from, for the run of ``seed``."""
    return 10_000 * (seed + 1) + 100 * k


def collected(ck, episodes: int, seed: int, actions: str = "policy"):
    """``episodes`` new episodes of the checkpoint's own stochastic policy, in a buffer; ``actions``
    as evaluation.collect takes it (the policy on the state, or its actions replayed)."""
    from grd_viz.learn.evaluation import collect
    from grd_viz.view.rollout import close_env, open_env, single_thread

    env = open_env(ck)
    try:
        with single_thread():
            limit = ck.env.max_episode_steps or 1000
            return collect(ck.agent(), env, episodes, seed, episodes * limit + limit, actions)
    finally:
        close_env(env)


def _rate(hits: list) -> float:
    return float(np.mean(hits)) if hits else math.nan


def summarize(rows: list[dict]) -> dict:
    """Pooled over runs: the rates by kind of non-parent and of placebo, false discoveries,
    recall alone and group-aware, coverage, agreement across reward scales."""
    edges = [(e, r) for r in rows for e in r["edges"]]
    null = [e for e, _ in edges if not e["true"]]
    structured = [p < 0.05 for r in rows for k in ("echo", "lead", "slow") for p in r["placebo_p"].get(k, [])]
    shadows = [p < 0.05 for r in rows for p in r["placebo_p"].get("shadow", [])]
    alone = [e for e, _ in edges if e["state"] == "confirmed"]
    strong = [(e, r) for e, r in edges if e["true"] and e["true_share"] >= 2 * r["floor"]]

    def found(e, r):  # confirmed alone, or in a confirmed group while no non-parent is confirmed alone
        clean = not any(x["state"] == "confirmed" and not x["true"] for x in r["edges"])
        return e["state"] == "confirmed" or (e["state"] == "in a confirmed group" and clean)

    by_kind = {}
    for e in null:
        by_kind.setdefault(e["type"], []).append(e["p"] < 0.05)
    per_run = [(float(np.mean([p < 0.05 for k in ("echo", "lead", "slow") for p in r["placebo_p"].get(k, [])])),
                _rate([e["p"] < 0.05 for e in r["edges"] if not e["true"]])) for r in rows]
    groups = [g for r in rows for g in r["groups"] if g["state"] == "confirmed"]
    parents_of = {r["run"]: {e["label"] for e in r["edges"] if e["true"]} for r in rows}
    empty_groups = [not (set(g["members"]) & parents_of[r["run"]]) for r in rows for g in r["groups"]
                    if g["state"] == "confirmed"]
    covered = [e["low"] <= e["true_share"] <= e["high"] for e, _ in edges if math.isfinite(e["high"])]
    covered90 = [e["low90"] <= e["true_share"] <= e["high90"] for e, _ in edges
                 if "high90" in e and math.isfinite(e["high90"])]
    agree = [a for r in rows for a in r.get("scale_agreement", [])]
    mean = lambda v: float(np.mean(v)) if len(v) else math.nan  # noqa: E731
    return {"runs": len(rows), "null_rate": mean([e["p"] < 0.05 for e in null]), "nulls": len(null),
            "by_kind": {k: (mean(v), len(v)) for k, v in sorted(by_kind.items())},
            "structured": mean(structured), "structured_n": len(structured), "shadows": mean(shadows),
            "shadows_n": len(shadows),
            "placebo_gap": mean([abs(a - b) for a, b in per_run if math.isfinite(b)]),
            "not_calibrated": mean([not r["calibrated"] for r in rows]),
            "false_discoveries": mean([not e["true"] for e in alone]), "confirmed": len(alone),
            "runs_with_nonparent_alone": mean([any(e["state"] == "confirmed" and not e["true"] for e in r["edges"])
                                               for r in rows]),
            "recall_alone": mean([e["state"] == "confirmed" for e, _ in strong]), "strong": len(strong),
            "recall_group": mean([found(e, r) for e, r in edges if e["true"]]),
            "parents": sum(1 for e, _ in edges if e["true"]),
            "groups_confirmed": len(groups), "groups_without_parent": mean(empty_groups),
            "coverage": mean(covered), "intervals": len(covered), "coverage90": mean(covered90),
            "intervals90": len(covered90), "scale_agreement": mean(agree),
            "f1_evidence": mean([r["f1_evidence"] for r in rows if "f1_evidence" in r]),
            "f1_learned": mean([r["f1_learned"] for r in rows if "f1_learned" in r]),
            "seconds": mean([r["seconds"] for r in rows])}


def _late(ck, key: str, last: int = 3) -> float:
    """The mean of a history series over the run's last ``last`` evaluations (2 episodes each: one
    evaluation alone is noisy)."""
    v = getattr(ck.history, key).numpy()
    v = v[np.isfinite(v)][-last:]
    return float(np.mean(v)) if len(v) else math.nan


def compare_uses(runs: Path) -> dict:
    """What the model uses (``--reward-edges``): per draw, seed 0 at 12k, the masks as learned
    against the edges the evidence confirms: late eval return, late corr(r~, r), and the s->r F1
    of the reward inputs each one's phi_rew reads."""
    rows = []
    for d in DRAWS:
        learned, decided = run_dir(runs, d, "default", 0, STEPS[0]), run_dir(runs, d, "evidence", 0, STEPS[0])
        a, b = _checkpoint_at(learned, STEPS[0]), _checkpoint_at(decided, STEPS[0])
        if a is None or b is None:
            continue
        s_true = np.asarray(a.env.true_masks["s2r"], float)
        # the set it trained with last: the edges confirmed alone or in a confirmed group
        stored = torch.load(decided / "checkpoint.pt", weights_only=True)["evidence"]["edges"]
        used = [e["state"] in ("confirmed", "in a confirmed group") for e in stored if e["kind"] == "state"]
        rows.append({"draw": d, "return_learned": _late(a, "eval_return"), "return_evidence": _late(b, "eval_return"),
                     "corr_learned": _late(a, "reward_corr"), "corr_evidence": _late(b, "reward_corr"),
                     "f1_learned": _f1(a.masks["greedy"]["s2r"].numpy(), s_true),
                     "f1_evidence": _f1((np.asarray(used) > 0.5).astype(float), s_true)})
    if not rows:
        return {"rows": []}
    # the return's difference relative to the learned masks' (a draw's return scale is its own); its
    # median, since one draw where one policy fails and the other does not dominates a mean
    rel = np.array([(r["return_evidence"] - r["return_learned"]) / max(abs(r["return_learned"]), 1e-9) for r in rows])
    rng = np.random.default_rng(0)
    boot = [float(np.median(rng.choice(rel, len(rel)))) for _ in range(4000)]
    dc = np.array([r["corr_evidence"] - r["corr_learned"] for r in rows])
    return {"rows": rows, "relative_return": float(np.median(rel)),
            "relative_return_90": [float(np.quantile(boot, 0.05)), float(np.quantile(boot, 0.95))],
            "wins": int(np.sum(rel > 0.02)), "ties": int(np.sum(np.abs(rel) <= 0.02)),
            "losses": int(np.sum(rel < -0.02)),
            "corr_difference": float(np.median(dc)),
            "f1_learned": float(np.mean([r["f1_learned"] for r in rows])),
            "f1_evidence": float(np.mean([r["f1_evidence"] for r in rows]))}


SIZES = (1, 2, 4)  # episodes collected from each 12k run's policy, in multiples of its buffer's
#: measured beside the default on the same episodes: Wald's form of the same regression, the
#: projected covariance measure, the return model without its pairwise products
ALTERNATIVES = {"wald": {"form": "wald"}, "projected": {"form": "projected"}, "no pairs": {"pairs": False}}


def score_all(a) -> None:
    """Every default-form run of ``--policies``: for the 12k runs, the evidence on its buffer (and
    at rewards x0.1, x10 for seed 0) and the alternatives on it; then, from its policy, on 1x, 2x
    and 4x the episodes a 12k buffer holds (the 4k runs: from 1x, the scale check and the
    alternatives too)."""
    from grd_viz.learn.evidence import EvidenceSettings

    runs = Path(a.runs)
    OUT.mkdir(parents=True, exist_ok=True)
    rows: dict[str, list[dict]] = {}
    steps = STEPS[0] if a.policies == "12k" else SHORT
    record = "evidence" if a.policies == "12k" else "evidence-4k"
    if a.actions == "replayed":
        return _score_replayed(a, runs, steps, record)
    for d, family, seed, run, ck in _reached(runs, steps):
        check = seed == 0 and family == "plain"
        episodes = STEPS[0] // ALL_DRAWS[d][1]
        if steps == STEPS[0]:
            ck, buf = _buffer_of(run, ck)
            row = score_buffer(ck, buf, run.name, seed, scale_check=check)
            row["draw"], row["seed"] = d, seed
            rows.setdefault(f"{family}: buffer", []).append(row)
            episodes = row["episodes"]
            print(f"{run.name}: {row['episodes']} episodes, floor {row['floor']:.1e}, {row['seconds']:.1f} s, "
                  f"confirmed {[e['label'] for e in row['edges'] if e['state'] == 'confirmed']}", flush=True)
        for k in SIZES:
            more = collected(ck, k * episodes, collect_seed(seed, k))
            got = score_buffer(ck, more, run.name, seed, scale_check=check and k == 1 and steps == SHORT)
            got["draw"], got["seed"] = d, seed
            rows.setdefault(f"{family}: collected {k}x", []).append(got)
            if k == 1:
                print(f"{run.name}: {got['episodes']} episodes collected, floor {got['floor']:.1e}, "
                      f"{got['seconds']:.1f} s, confirmed "
                      f"{[e['label'] for e in got['edges'] if e['state'] == 'confirmed']}", flush=True)
                first = more
        base = buf if steps == STEPS[0] else first  # the alternatives on the buffer, or on the 1x collected
        for name, kw in ALTERNATIVES.items():
            alt = score_buffer(ck, base, run.name, seed, EvidenceSettings(**kw))
            rows.setdefault(f"{family}: {'buffer' if steps == STEPS[0] else 'collected 1x'}, {name}",
                            []).append(alt)
    if not rows and not a.mujoco and not a.collect_mujoco:
        raise SystemExit(f"score: no {a.policies} default run under {runs}; train them with "
                         f"`python bench/evidence.py train --only {'4k' if a.policies == '4k' else '12k-default'}`")
    results = {"policies": a.policies, "synthetic": {name: {"rows": r, "summary": summarize(r)}
                                                     for name, r in rows.items()},
               "mujoco": {}, "uses": compare_uses(runs)}
    for path in a.mujoco:
        ck, buf = _buffer_of(Path(path))
        results["mujoco"][Path(path).name] = score_buffer(ck, buf, Path(path).name, 0, truth=False)
    for spec in a.collect_mujoco:
        path, n = spec.rsplit(":", 1)
        ck = load_checkpoint(path)
        results["mujoco"][f"{Path(path).parent.name} ({n} collected)"] = score_buffer(ck, collected(ck, int(n), 0),
                                                                                     Path(path).parent.name, 0,
                                                                                     truth=False)
    (OUT / f"{record}.json").write_text(json.dumps(results, indent=1, default=float))
    (OUT / f"{record}.md").write_text(report(results))
    print(report(results))


def _score_replayed(a, runs: Path, steps: int, record: str) -> None:
    """``score --actions replayed``: on every run, 1x, 2x and 4x its episodes collected with its
    policy's actions replayed (evaluation.collect), on the same env seeds as the closed-loop rows;
    added to the stored record beside those rows, the rest of it kept."""
    path = OUT / f"{record}.json"
    if not path.exists():
        raise SystemExit(f"score --actions replayed: no {path} to add to; run `python bench/evidence.py score` first")
    results = json.loads(path.read_text())
    new: dict[str, list[dict]] = {}
    for d, family, seed, run, ck in _reached(runs, steps):
        stored = _rows_of(results["synthetic"], f"{family}: buffer", d, seed)
        episodes = stored[0]["episodes"] if stored and steps == STEPS[0] else STEPS[0] // ALL_DRAWS[d][1]
        for k in SIZES:
            got = score_buffer(ck, collected(ck, k * episodes, collect_seed(seed, k), "replayed"),
                               run.name, seed, level90=True)
            got["draw"], got["seed"] = d, seed
            new.setdefault(f"{family}: collected {k}x, replayed", []).append(got)
            print(f"{run.name}: {k}x replayed, {got['episodes']} episodes, {got['seconds']:.1f} s, confirmed "
                  f"{[e['label'] for e in got['edges'] if e['state'] == 'confirmed']}", flush=True)
    if not new:
        raise SystemExit(f"score: no {a.policies} default run under {runs}")
    old = {k: v for k, v in results["synthetic"].items() if not k.endswith(", replayed")}
    synthetic = {}
    for key, value in old.items():  # each replayed row right after its closed-loop one
        synthetic[key] = value
        if f"{key}, replayed" in new:
            synthetic[f"{key}, replayed"] = {"rows": new[f"{key}, replayed"],
                                            "summary": summarize(new[f"{key}, replayed"])}
    results["synthetic"] = synthetic
    path.write_text(json.dumps(results, indent=1, default=float))
    (OUT / f"{record}.md").write_text(report(results))
    print(report(results))


def actions_check(a) -> None:
    """``actions``: what the two ways of acting give on the MuJoCo checkpoints named with
    ``--collect-mujoco CKPT:N``: N episodes acting on the state and N replaying the actions, their
    mean length and return (``bench/out/evidence/actions.txt``)."""
    from grd_viz.learn.evaluation import collect
    from grd_viz.view.rollout import close_env, open_env, single_thread

    if not a.collect_mujoco or any(not spec.rpartition(":")[2].isdigit() for spec in a.collect_mujoco):
        raise SystemExit("actions: name the checkpoints and episodes as --collect-mujoco CKPT:N ...")
    lines = [f"$ python bench/evidence.py actions {shlex.join(sys.argv[2:])}"]
    for spec in a.collect_mujoco:
        path, n = spec.rsplit(":", 1)
        ck = load_checkpoint(path)
        env = open_env(ck)
        try:
            with single_thread():
                for actions in ("policy", "replayed"):
                    buf = collect(ck.agent(), env, int(n), 0, int(n) * (ck.env.max_episode_steps or 1000), actions)
                    length, ret = (np.array([e[i] for e in buf.episodes.values()]) for i in (1, 2))
                    lines.append(f"{path} ({ck.env.id}), {n} episodes, actions {actions}: length {length.mean():.1f} "
                                 f"(sd {length.std():.1f}), return {ret.mean():.1f} (sd {ret.std():.1f})")
                    print(lines[-1], flush=True)
        finally:
            close_env(env)
    (OUT / "actions.txt").write_text("\n".join(lines) + "\n")


# ---------------------------------------------------------------------------- development draws
#: Development draws for the test's own choices (its step features): RandomMDP structures from
#: their own seed, never among DRAWS or INTERACTION_DRAWS, with a fixed random policy instead of a
#: trained one, so they cost collection only. What is chosen on them is then measured once on the
#: held-out draws.
DEV_SEED = 20261223
DEV_DRAWS = {**draws(12, DEV_SEED, "D", 5000), **draws(4, DEV_SEED + 1, "J", 6000, interaction=True)}
#: more development draws with an interaction, from their own seed (``dev --dev-draws interaction``):
#: does the held-out interaction draws' leak appear where the test may be worked on?
DEV_INTERACTION = draws(12, DEV_SEED + 2, "K", 7000, interaction=True)
#: the step model's forms measured on them (EvidenceSettings' fields)
DEV_VARIANTS: dict[str, dict] = {
    "default": {}, "hinges at 1": {"knots": (1.0,)}, "return model on 4": {"return_basis": 4},
    "return model on 9": {"return_basis": 9}, "mix": {"mix": True},
    # richer step models, measured with the four functions of "hinges at 1"
    "lagbasis": {"knots": (1.0,), "more": ("lagbasis",)}, "pairs": {"knots": (1.0,), "more": ("pairs",)},
    "cube": {"knots": (1.0,), "more": ("cube",)}, "lagbasis+pairs": {"knots": (1.0,), "more": ("lagbasis", "pairs")},
    "epbasis": {"more": ("epbasis",)},
    # the intervals at level 0.9 (coverage only: p and the confirmed states are the default's), and
    # the test reading each candidate's four functions (z, z^2 and the hinges) instead of two
    "level 0.9": {"level": 0.9}, "basis 4": {"basis": 4}, "basis 4, level 0.9": {"basis": 4, "level": 0.9},
    # the same, the step model reading the others' whole basis at lags -1 and +1 too, so a proxy's
    # nonlinear functions are residualised on its parent's (on every step, with no return involved)
    "lagbasis, level 0.9": {"more": ("lagbasis",), "level": 0.9},
    "basis 4 lagbasis, level 0.9": {"basis": 4, "more": ("lagbasis",), "level": 0.9},
    # the test reading the candidate's products with every other input where the return model reads them
    "products, level 0.9": {"products": "all", "level": 0.9},
    "product direction, level 0.9": {"products": "direction", "level": 0.9},
    # the test reading z clipped at +-1 too: an odd saturating function, one degree of freedom more
    "clip, level 0.9": {"clip": True, "level": 0.9},
    # the test reading z^3 too, an odd function whose conditional mean given a proxy's polynomials under
    # additive noise stays among them (a hinge's does not); with and without the others' basis at lags -1, +1
    "cube3, level 0.9": {"cube": True, "basis": 3, "level": 0.9}, "cube3": {"cube": True, "basis": 3},
    "cube3 lagbasis, level 0.9": {"cube": True, "basis": 3, "more": ("lagbasis",), "level": 0.9},
    # z^3 in the step and return models only, the test reading z and z^2 (no degree of freedom more)
    "cube2, level 0.9": {"cube": True, "level": 0.9}, "cube2": {"cube": True}}


class _LinearPolicy:
    """u = tanh(W s + b + 0.5 noise): actions that depend on the state linearly before the squash."""

    def __init__(self, obs_dim: int, act_dim: int, seed: int):
        g = np.random.default_rng([seed, 7])
        self.W = g.normal(0, 1.5 / math.sqrt(obs_dim), (act_dim, obs_dim))
        self.b = g.normal(0, 0.3, act_dim)
        self.g = np.random.default_rng([seed, 8])

    def act(self, obs):
        return np.tanh(self.W @ np.asarray(obs, np.float64) + self.b + 0.5 * self.g.normal(size=len(self.b)))


class _OpenLoopPolicy:
    """u = tanh(b + 0.8 noise): actions independent of the state, so no input is the policy's
    inverse of another."""

    def __init__(self, obs_dim: int, act_dim: int, seed: int):
        self.b = np.random.default_rng([seed, 7]).normal(0, 0.3, act_dim)
        self.g = np.random.default_rng([seed, 8])

    def act(self, obs):
        return np.tanh(self.b + 0.8 * self.g.normal(size=len(self.b)))


class _RandomPolicy:
    """A stand-in for a learned policy: u = tanh(W2 relu(W1 s + b1) + b2 + 0.2 noise), a random
    two-layer network of 32 units from ``seed``, so the actions depend on the state nonlinearly and
    with little noise, as a trained SAC policy's do."""

    def __init__(self, obs_dim: int, act_dim: int, seed: int, hidden: int = 32, noise: float = 0.2):
        g = np.random.default_rng([seed, 7])
        self.W1, self.b1 = g.normal(0, 3.0 / math.sqrt(obs_dim), (hidden, obs_dim)), g.normal(0, 0.5, hidden)
        self.W2, self.b2 = g.normal(0, 1.5 / math.sqrt(hidden), (act_dim, hidden)), g.normal(0, 0.3, act_dim)
        self.noise, self.g = noise, np.random.default_rng([seed, 8])

    def act(self, obs):
        h = np.maximum(self.W1 @ np.asarray(obs, np.float64) + self.b1, 0.0)
        return np.tanh(self.W2 @ h + self.b2 + self.noise * self.g.normal(size=len(self.b2)))


def dev_policy(make, env, draw: str, seed: int):
    """The development policy of class ``make`` for one draw and policy seed."""
    return make(env.observation_space.shape[0], env.action_space.shape[0], 100 * seed + int(draw[1:3]))


def dev_episodes(policy, env, T: int, seed: int, k: int, actions: str = "policy"):
    """k x a 12k buffer's episodes of a development policy (of policy seed ``seed``), in a buffer."""
    from grd_viz.learn.evaluation import collect

    n = k * (STEPS[0] // T)
    return collect(policy, env, n, 1000 * seed + 10 * k, n * T + T, actions)


def dev_all(a) -> None:
    """The step model's forms (``DEV_VARIANTS``) side by side on the development draws, 1x and 4x."""
    from grd_viz.envs.make import make_env
    from grd_viz.learn import evidence
    from grd_viz.learn.evidence import EvidenceSettings

    rows: dict[str, list[dict]] = {}

    def mixed(r: list[dict]) -> str:
        hits = [p < 0.05 for row in r for p in row["placebo_p"].get("mix", [])]
        return f"{np.mean(hits):.3f}" if hits else "-"

    for d, (kw, T) in (DEV_INTERACTION if a.dev_draws == "interaction" else DEV_DRAWS).items():
        family = "interaction" if d.startswith(("J", "K")) else "plain"
        for seed in a.dev_seeds:
            env = make_env(ENV, kw, T)
            obs_labels, act_labels = list(env.unwrapped.observation_labels), list(env.unwrapped.action_labels)
            make = {"linear": _LinearPolicy, "open": _OpenLoopPolicy, "network": _RandomPolicy,
                    "replay": _RandomPolicy}[a.dev_policy]
            policy = dev_policy(make, env, d, seed)
            for k in a.sizes:
                buf = dev_episodes(policy, env, T, seed, k, "replayed" if a.dev_policy == "replay" else "policy")
                shares, kinds = true_shares(buf, env), _kinds(env)
                for name in a.variants:
                    t0 = time.perf_counter()
                    ev = evidence.take(buf, (obs_labels, act_labels), 0, seed, EvidenceSettings(**DEV_VARIANTS[name]))
                    edges = [{"label": e.label, "true": kinds[(e.kind, e.index)] == "parent",
                              "type": kinds[(e.kind, e.index)], "state": e.state, "p": e.p, "low": e.low,
                              "high": e.high, "true_share": shares.get((e.kind, e.index), 0.0)} for e in ev.edges]
                    rows.setdefault(f"{family} {k}x {name}", []).append(
                        {"run": f"{d}-s{seed}", "floor": ev.floor, "calibrated": ev.calibrated, "edges": edges,
                         "placebo_p": ev.placebo_p, "groups": [vars(g) for g in ev.groups],
                         "seconds": time.perf_counter() - t0})
            env.close()
        print(f"{d}: done", flush=True)
    lines = ["| data | runs | non-parents p < 0.05 | echo | child | parent of a parent | other | structured placebos "
             "| mixed placebos | shadows | not calibrated | runs with a non-parent alone | recall alone "
             "| group-aware recall | coverage | seconds |", "|" + " --- |" * 16]
    for name, r in rows.items():
        s = summarize(r)
        kind = {k: f"{v:.3f} ({n})" for k, (v, n) in s["by_kind"].items()}
        lines.append(f"| {name} | {s['runs']} | {s['null_rate']:.3f} ({s['nulls']}) | {kind.get('echo', '-')} | "
                     f"{kind.get('child', '-')} | {kind.get('parent of a parent', '-')} | {kind.get('other', '-')} | "
                     f"{s['structured']:.3f} | {mixed(r)} | {s['shadows']:.3f} | {s['not_calibrated']:.2f} | "
                     f"{s['runs_with_nonparent_alone']:.2f} | {s['recall_alone']:.2f} ({s['strong']}) | "
                     f"{s['recall_group']:.2f} | {s['coverage']:.2f} | {s['seconds']:.1f} |")
    text = "\n".join(lines)
    (OUT / f"{a.name}.md").write_text("# The step model's forms on the development draws\n\n`python bench/evidence.py "
                                      "dev " + shlex.join(sys.argv[2:]) + "`\n\n" + text + "\n")
    (OUT / f"{a.name}.json").write_text(json.dumps(rows, default=float))
    print(text)


def _inverse_features(policy, z: np.ndarray, mean: np.ndarray, std: np.ndarray, j: int, d_s: int,
                      grid: int = 41) -> np.ndarray:
    """(N, 2): the policy's inverse for state dim j at each step, E[z_j | a_t, the other dims of
    s_t] under the known policy (:class:`_RandomPolicy`: a = tanh(m(s) + noise)) and z_j's
    standard normal marginal as its prior, with its square: what the actions say of z_j."""
    x = z * std + mean
    s, a = x[:, :d_s], np.clip(x[:, d_s:], -0.999, 0.999)
    target = np.arctanh(a)                                   # m(s) + noise
    values = np.linspace(-3.5, 3.5, grid)
    logw = np.empty((len(z), grid))
    for g, v in enumerate(values):
        s2 = s.copy()
        s2[:, j] = v * std[j] + mean[j]
        h = np.maximum(s2 @ policy.W1.T + policy.b1, 0.0)
        m = h @ policy.W2.T + policy.b2
        logw[:, g] = -0.5 * np.sum((target - m) ** 2, 1) / policy.noise ** 2 - 0.5 * v ** 2
    w = np.exp(logw - logw.max(1, keepdims=True))
    w /= w.sum(1, keepdims=True)
    post = w @ values
    return np.stack([post, w @ values ** 2], 1)


def dev_features(a) -> None:
    """``dev-features``: each non-parent's test of the plain development draws (4x, one policy seed)
    with the step model as it is, and with more columns of the other inputs at the step added to
    it, fitted per candidate: ``--features`` random ReLU features, or (``--inverse``) the known
    policy's inverse for the candidate (:func:`_inverse_features`). Does a nonlinear step model
    mend the 4x leak?"""
    from grd_viz.envs.make import make_env
    from grd_viz.learn.design import StepDesign, episode_of_rows, episodes_of
    from grd_viz.learn.evidence import _ReturnModels, fold_of

    seed, out = a.dev_seeds[0], {}
    for d, (kw, T) in DEV_DRAWS.items():
        if not d.startswith("D"):
            continue
        env = make_env(ENV, kw, T)
        kinds, d_s = _kinds(env), env.observation_space.shape[0]
        policy = dev_policy(_RandomPolicy, env, d, seed)
        buf = dev_episodes(policy, env, T, seed, 4)
        ep = episodes_of(buf)
        E, D = ep.n_episodes, ep.n_inputs
        folds = fold_of(ep.index, max(2, min(10, E // 3)))
        design = StepDesign(ep, folds)
        returns = _ReturnModels(ep, design, folds, True)
        var_y = float(np.var(ep.y)) or 1.0
        g, epi = np.random.default_rng(0), episode_of_rows(ep)
        for j in range(D):
            kind = kinds[("state", j) if j < d_s else ("action", j - d_s)]
            if kind == "parent":
                continue
            eps, _ = returns.fit([j])
            own, tg = design.block(j), design.targets(j)[:2]
            p0 = dml.hotelling_test(eps, design.residuals(own, tg), var_y, interval=False).p
            others = [i for i in range(D) if i != j]
            W = g.normal(0, 1.5 / math.sqrt(len(others)), (len(others), a.features))
            b = g.uniform(-1.5, 1.5, a.features)
            inv = _inverse_features(policy, ep.z, ep.mean, ep.scale, j, d_s) if a.inverse and j < d_s else None
            width = inv.shape[1] if inv is not None else a.features
            pred = np.setdiff1d(np.arange(design.P), own)
            GXF, GFF, MF = np.zeros((design.P, width)), np.zeros((width, width)), np.zeros((E, width))
            for sl, X in design.chunks():  # the design's rows again, beside the features
                F = inv[sl] if inv is not None else np.maximum(ep.z[sl][:, others] @ W + b, 0.0)
                GXF += X.T @ F
                GFF += F.T @ F
                np.add.at(MF, epi[sl], F)
            MF /= ep.length[:, None]
            G = design.Gsum
            A = np.block([[G[np.ix_(pred, pred)], GXF[pred]], [GXF[pred].T, GFF]])
            A += np.diag(1e-7 * np.maximum(np.diag(A) / len(ep.z), 1e-12) * len(ep.z))
            beta = np.linalg.solve(A, np.concatenate([G[np.ix_(pred, tg)], GXF[tg].T], 0))
            xi = design.M[:, tg] - np.concatenate([design.M[:, pred], MF], 1) @ beta
            p1 = dml.hotelling_test(eps, xi, var_y, interval=False).p
            out.setdefault(kind, []).append((p0 < 0.05, p1 < 0.05))
        env.close()
        print(f"{d}: done", flush=True)
    what = "The known policy's inverse" if a.inverse else "Random ReLU features"
    cmd = "--inverse" if a.inverse else f"--features {a.features}"
    lines = [f"# {what} in the step model: plain development draws, 4x, policy seed {seed}", "",
             f"`python bench/evidence.py dev-features {cmd} --dev-seeds {seed}`", "",
             "| non-parents | tests | p < 0.05, the step model as it is | with the features |",
             "| --- | --- | --- | --- |"]
    every = [x for v in out.values() for x in v]
    for kind, v in sorted(out.items()) + [("all", every)]:
        v = np.array(v)
        lines.append(f"| {kind} | {len(v)} | {v[:, 0].mean():.3f} | {v[:, 1].mean():.3f} |")
    text = "\n".join(lines) + "\n"
    (OUT / f"dev-{'inverse' if a.inverse else f'features-{a.features}'}-s{seed}.md").write_text(text)
    print(text)


def wilson(rate: float, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The 95% Wilson score interval of a proportion ``rate`` of ``n``."""
    if not n or not math.isfinite(rate):
        return math.nan, math.nan
    centre, half = rate + z * z / (2 * n), z * math.sqrt(rate * (1 - rate) / n + z * z / (4 * n * n))
    return max(0.0, (centre - half) / (1 + z * z / n)), min(1.0, (centre + half) / (1 + z * z / n))


def report(results: dict) -> str:
    source = ("`python bench/evidence.py score`: the evidence on the 12k-step runs of the default L_sp (10 RandomMDP "
              "draws and 4 with an interaction, 2 seeds), on their buffers and on 1x, 2x and 4x their episodes "
              "collected from their policies, acting on the state, and (rows marked replayed, `score --actions "
              "replayed`) replaying the policy's actions from its other episodes"
              if results.get("policies", "12k") == "12k" else
              "`python bench/evidence.py score --policies 4k`: the evidence on episodes collected from the policies "
              "of 4k-step runs of the default L_sp (2000 random steps, then 2000 of learning; 10 RandomMDP draws and "
              "4 with an interaction, 2 seeds): 1x, 2x and 4x the episodes a 12k-step buffer holds")
    lines = ["# The evidence of the reward edges on held-out draws", "", source + "; each row pools its runs.", "",
             "| data | runs | non-parents p < 0.05 | structured placebos | shadows | gap per run | runs not calibrated "
             "| false discoveries alone | runs with a non-parent alone | recall alone, share >= 2x floor "
             "| group-aware recall | confirmed groups without a parent | 95% interval coverage "
             "| same state x0.1, x10 | seconds |", "|" + " --- |" * 15]
    for name, r in results["synthetic"].items():
        s = r["summary"]
        lines.append(f"| {name} | {s['runs']} | {s['null_rate']:.3f} ({s['nulls']}) | {s['structured']:.3f} "
                     f"({s['structured_n']}) | {s['shadows']:.3f} ({s['shadows_n']}) | {s['placebo_gap']:.3f} | "
                     f"{s['not_calibrated']:.2f} | {s['false_discoveries']:.3f} ({s['confirmed']}) | "
                     f"{s['runs_with_nonparent_alone']:.2f} | {s['recall_alone']:.2f} ({s['strong']}) | "
                     f"{s['recall_group']:.2f} ({s['parents']}) | {s['groups_without_parent']:.2f} "
                     f"({s['groups_confirmed']}) | {s['coverage']:.2f} ({s['intervals']}) | "
                     f"{s['scale_agreement']:.3f} | {s['seconds']:.1f} |")
    def cell(rate, n):
        lo, hi = wilson(rate, n)
        return f"{rate:.3f} of {n} [{lo:.3f}, {hi:.3f}]" if n else "-"

    # the collected sizes both families have, either way of acting (not the alternatives' rows)
    pooled = [m.group(1) for k in results["synthetic"] if (m := re.fullmatch(r"plain: (collected \dx(, replayed)?)", k))
              and f"interaction: {m.group(1)}" in results["synthetic"]]
    if pooled:
        lines += ["", "Pooled over both families (plain and interaction draws), with the 95% Wilson interval over "
                  "edges (the edges of a run are not independent, so the intervals are narrower than the truth):",
                  "", "| data | runs | non-parents p < 0.05 | false discoveries alone | runs with a non-parent alone "
                  "| recall alone, share >= 2x floor | group-aware recall | 95% interval coverage "
                  "| 90% interval coverage |", "|" + " --- |" * 9]
        for size in pooled:
            s = summarize(results["synthetic"][f"plain: {size}"]["rows"]
                          + results["synthetic"][f"interaction: {size}"]["rows"])
            lines.append(f"| {size} | {s['runs']} | {cell(s['null_rate'], s['nulls'])} | "
                         f"{cell(s['false_discoveries'], s['confirmed'])} | {s['runs_with_nonparent_alone']:.2f} | "
                         f"{cell(s['recall_alone'], s['strong'])} | {cell(s['recall_group'], s['parents'])} | "
                         f"{cell(s['coverage'], s['intervals'])} | {cell(s['coverage90'], s['intervals90'])} |")
    with90 = [k for k, r in results["synthetic"].items() if any("high90" in e for row in r["rows"][:1]
                                                                   for e in row["edges"])]
    if with90:
        lines += ["", "Where the 90% intervals miss the true share (its share given every other input):", ""]
        for key in with90:
            miss, ratio, n = {"above": 0, "below": 0, "non-parent": 0}, [], 0
            for row in results["synthetic"][key]["rows"]:
                for e in row["edges"]:
                    if not math.isfinite(e["high90"]):
                        continue
                    n += 1
                    if e["low90"] <= e["true_share"] <= e["high90"]:
                        continue
                    if not e["true"]:
                        miss["non-parent"] += 1
                        continue
                    miss["above" if e["true_share"] > e["high90"] else "below"] += 1
                    ratio.append(e["true_share"] / max(e["effect"], 1e-12))
            lines.append(f"- {key}: {sum(miss.values())} of {n} miss: a parent's true share above its interval "
                         f"{miss['above']}, below it {miss['below']}, a non-parent's (share 0) {miss['non-parent']}; "
                         f"among the parents missed, the true share a median {np.median(ratio):.1f} times the "
                         f"estimate" if ratio else f"- {key}: {sum(miss.values())} of {n} miss")
    lines += ["", "Non-parents with p < 0.05 by kind:", ""]
    for name, r in results["synthetic"].items():
        lines.append(f"- {name}: " + ", ".join(f"{k} {v[0]:.3f} ({v[1]})" for k, v in r["summary"]["by_kind"].items()))
    first = "buffer" if results.get("policies", "12k") == "12k" else "collected 1x"
    main = results["synthetic"].get(f"plain: {first}")
    if main:
        lines += ["", f"Per run ({first}):", "",
                  "| draw | seed | episodes | floor | non-parents p < 0.05 | structured placebos p < 0.05 "
                  "| confirmed alone | confirmed groups | calibrated |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for row in main["rows"] + results["synthetic"].get(f"interaction: {first}", {"rows": []})["rows"]:
            alone = ", ".join(f"{e['label']}{'' if e['true'] else ' (non-parent)'}" for e in row["edges"]
                              if e["state"] == "confirmed")
            groups = "; ".join("{" + ", ".join(g["members"]) + "}" for g in row["groups"] if g["state"] == "confirmed")
            nulls = [e["p"] < 0.05 for e in row["edges"] if not e["true"]]
            fake = [p < 0.05 for k in ("echo", "lead", "slow") for p in row["placebo_p"].get(k, [])]
            lines.append(f"| {row['draw']} | {row['seed']} | {row['episodes']} | {row['floor']:.1e} | "
                         f"{sum(nulls)} of {len(nulls)} | {sum(fake)} of {len(fake)} | {alone or '-'} | "
                         f"{groups or '-'} | {'yes' if row['calibrated'] else 'no'} |")
    lines += uses_lines(results.get("uses", {"rows": []}))
    for name, row in results["mujoco"].items():
        lines += ["", f"## {name} (step {row['step']}, {row['episodes']} episodes, floor {row['floor']:.1e}, "
                  f"{'calibrated' if row['calibrated'] else 'NOT calibrated'})", "",
                  "| edge | state | effect [95%] | p | group |", "| --- | --- | --- | --- | --- |"]
        for e in row["edges"]:
            lines.append(f"| {e['label']} | {e['state']} | {e['effect']:.2e} [{e['low']:.2e}, {e['high']:.2e}] | "
                         f"{e['p']:.2g} | {e['group']} |")
        lines += [f"- group {g['id']} ({', '.join(g['members'])}): {g['state']}, p {g['p']:.2g}" for g in row["groups"]]
    return "\n".join(lines) + "\n"


def uses_lines(u: dict) -> list[str]:
    """The table of what the model uses: the masks as learned beside the evidence's edges."""
    lines: list[str] = []
    if u["rows"]:
        lines += ["", "## What the model uses: the masks as learned or the edges the evidence finds", "",
                  f"Seed 0, 12k steps, `--reward-edges learned` against `--reward-edges evidence`; the return and "
                  f"corr(r~, r) are the means of the last 3 evaluations (2 episodes each). Over {len(u['rows'])} draws "
                  f"the return with the evidence's edges differs by a median {u['relative_return']:+.1%} (90% "
                  f"bootstrap interval over draws {u['relative_return_90'][0]:+.1%} to "
                  f"{u['relative_return_90'][1]:+.1%}): "
                  f"higher by more than 2% on {u['wins']}, within 2% on {u['ties']}, lower on {u['losses']}; "
                  f"corr(r~, r) by a median {u['corr_difference']:+.3f}; the s->r F1 of what phi_rew reads is "
                  f"{u['f1_evidence']:.2f} against {u['f1_learned']:.2f}.", "",
                  "| draw | return: learned | evidence | corr(r~, r): learned | evidence | s->r F1: learned "
                  "| evidence |",
                  "|" + " --- |" * 7]
        for r in u["rows"]:
            lines.append(f"| {r['draw']} | {r['return_learned']:.1f} | {r['return_evidence']:.1f} | "
                         f"{r['corr_learned']:.3f} | {r['corr_evidence']:.3f} | {r['f1_learned']:.2f} | "
                         f"{r['f1_evidence']:.2f} |")
    return lines


def uses_only(a) -> None:
    """``uses``: the what-the-model-uses comparison alone, on the runs there are
    (``bench/out/evidence/uses.md``); the same section of ``evidence.md`` is brought up to date
    with it, so the comparison is written once."""
    OUT.mkdir(parents=True, exist_ok=True)
    u = compare_uses(Path(a.runs))
    if not u["rows"]:
        raise SystemExit(f"uses: no draw under {a.runs} has both its 12k runs (default and evidence, seed 0); "
                         "train them with `python bench/evidence.py train --only uses`")
    text = "\n".join(["# What the model uses", "", "`python bench/evidence.py uses`", *uses_lines(u)]) + "\n"
    (OUT / "uses.md").write_text(text)
    (OUT / "uses.json").write_text(json.dumps(u, indent=1, default=float))
    if (OUT / "evidence.json").exists():
        results = json.loads((OUT / "evidence.json").read_text())
        results["uses"] = u
        (OUT / "evidence.json").write_text(json.dumps(results, indent=1, default=float))
        (OUT / "evidence.md").write_text(report(results))
    print(text)


def masks(a) -> None:
    """``masks``: the s->r F1 of the learned mask on the 50k runs there are (both forms of L_sp),
    beside the same run's mask at 12k and the edges the evidence decides (alone or in a confirmed
    group) on the 50k buffer (``bench/out/evidence/masks-50k.md``)."""
    runs, rows = Path(a.runs), []
    for d, form, seed in itertools.product(DRAWS, FORMS, SEEDS):
        run = run_dir(runs, d, form, seed, STEPS[1])
        ck = _checkpoint_at(run, STEPS[1])
        if ck is None:
            continue
        ck, buf = _buffer_of(run, ck)
        row = score_buffer(ck, buf, run.name, seed)
        early = run_dir(runs, d, form, seed, STEPS[0]) / "checkpoint.pt"
        first = load_checkpoint(early) if early.exists() else None
        f1_12k = (_f1(first.masks["greedy"]["s2r"].numpy(), np.asarray(ck.env.true_masks["s2r"], float))
                  if first is not None and first.step >= STEPS[0] else math.nan)
        rows.append({"draw": d, "form": form, "seed": seed, "episodes": row["episodes"], "f1_learned_12k": f1_12k,
                     "f1_learned": row["f1_learned"], "f1_evidence": row["f1_evidence"]})
        print(f"{run.name}: F1 learned {f1_12k:.2f} at 12k, {row['f1_learned']:.2f} at 50k; "
              f"evidence {row['f1_evidence']:.2f} on {row['episodes']} episodes", flush=True)
    if not rows:
        raise SystemExit(f"masks: no run under {runs} has reached {STEPS[1]} steps; train them with "
                         "`python bench/evidence.py train --only 50k`")
    lines = ["# The learned s->r mask at 50k steps", "", "`python bench/evidence.py masks`: per 50k-step run (both "
             f"forms of L_sp, {len(SEEDS)} seeds of the {len(DRAWS)} draws), the s->r F1 of the greedy mask at 12k "
             "and at 50k, and of the edges the evidence decides (alone or in a confirmed group) on the 50k buffer.",
             "",
             f"{len(rows)} of {len(DRAWS) * len(FORMS) * len(SEEDS)} runs have reached 50k.", "",
             "| form | runs | mask at 12k | mask at 50k | evidence on the 50k buffer |",
             "| --- | --- | --- | --- | --- |"]
    for form in FORMS:
        r = [x for x in rows if x["form"] == form]
        if r:
            m = {k: np.nanmean([x[k] for x in r]) for k in ("f1_learned_12k", "f1_learned", "f1_evidence")}
            lines.append(f"| {form} | {len(r)} | {m['f1_learned_12k']:.2f} | {m['f1_learned']:.2f} | "
                         f"{m['f1_evidence']:.2f} |")
    lines += ["", "| run | episodes | mask at 12k | mask at 50k | evidence |", "| --- | --- | --- | --- | --- |"]
    lines += [f"| {x['draw']}-{x['form']}-s{x['seed']} | {x['episodes']} | {x['f1_learned_12k']:.2f} | "
              f"{x['f1_learned']:.2f} | {x['f1_evidence']:.2f} |" for x in rows]
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "masks-50k.md").write_text("\n".join(lines) + "\n")
    (OUT / "masks-50k.json").write_text(json.dumps(rows, indent=1, default=float))
    print("\n".join(lines))


def cost(a) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from grd_viz.learn import evidence
    from grd_viz.learn.evaluation import collect
    from grd_viz.view.rollout import close_env, open_env, single_thread

    ck = load_checkpoint(ROOT / "models" / "HalfCheetah-grd-s0" / "checkpoint.pt")
    env = open_env(ck)
    t0 = time.perf_counter()
    with single_thread():
        buf = collect(ck.agent(), env, 200, 0, 200_000)
    close_env(env)
    collected = time.perf_counter() - t0
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        ev = evidence.take(buf, (ck.obs_labels, ck.act_labels), ck.step, 0)
        times.append(time.perf_counter() - t0)
    records = [json.loads(line) for line in (ck.path.parent / "metrics.jsonl").read_text().splitlines()]
    sps = float(np.median([r["sps"] for r in records if r.get("kind") == "train" and r.get("sps")]))
    between = ck.config.eval_every / sps
    take = float(np.median(times))
    lines = [f"HalfCheetah-v5, the shipped model's policy: {buf.n_complete} episodes, {buf.size} steps in the buffer "
             f"(collected in {collected:.0f} s)",
             f"one taking of the evidence: median {take:.2f} s of 3 ({', '.join(f'{t:.2f}' for t in times)}); "
             f"{len(ev.edges)} edges, floor {ev.floor:.2e}",
             f"training between two evaluations: eval_every {ck.config.eval_every} / {sps:.1f} env steps/s "
             f"(median of its run's records) = {between:.0f} s",
             f"ratio: {take / between:.4f} of the training time between evaluations (target <= 0.10)",
             f"torch threads {__import__('torch').get_num_threads()}, machine load {os.getloadavg()[0]:.1f}"]
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "cost.txt").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


#: The rules that turn a run's p-values into "confirmed alone", measured by ``rules``.
RULES = {"Holm at 0.1 (the default)": lambda p: dml.holm(p, 0.1) & (p < 0.05),
         "Benjamini-Hochberg at q = 0.1": lambda p: dml.benjamini_hochberg(p, 0.1) & (p < 0.05)}


def rules(a) -> None:
    """Each rule of RULES re-applied to the p-values of the edges the stored records hold
    (``--records``: a JSON of ``dev`` or ``score``), beside what the same rule gives when every
    non-parent's p is replaced by a uniform draw (a test exactly at its level, the parents' p as
    measured): the runs that confirm a non-parent alone, the false discoveries among the edges
    confirmed alone, and recall alone of the parents whose true share is at least twice the floor.
    Only the decisions alone are re-made; the groups are as the records hold them."""
    if not a.records:
        raise SystemExit("rules: name the records to re-decide with --records FILE.json (of dev or score)")
    for path in a.records:
        if not Path(path).is_file():
            raise SystemExit(f"rules: {path}: no such file; --records takes JSON records of dev or score")
    rng = np.random.default_rng(0)
    lines = ["| records | rule | runs | runs with a non-parent alone | at an exact level (90% of draws) | "
             "false discoveries alone | recall alone, share >= 2x floor |", "|" + " --- |" * 7]
    for path in a.records:
        data = json.loads(Path(path).read_text())
        if "synthetic" in data:  # score's: {name: {"rows": [...]}}
            data = {k: v["rows"] for k, v in data["synthetic"].items() if "," not in k}
        for key, rows in data.items():
            if a.keys and not any(k in key for k in a.keys):
                continue
            for name, rule in RULES.items():
                hits, exact, false, confirmed, found, strong = [], [], 0, 0, 0, 0
                for r in rows:
                    p = np.array([e["p"] for e in r["edges"]], float)
                    true = np.array([e["true"] for e in r["edges"]], bool)
                    big = np.array([e["true"] and e["true_share"] >= 2 * r["floor"] for e in r["edges"]], bool)
                    c = rule(p)
                    hits.append(bool(np.any(c & ~true)))
                    false, confirmed = false + int(np.sum(c & ~true)), confirmed + int(c.sum())
                    found, strong = found + int(np.sum(c & big)), strong + int(big.sum())
                    draws = []
                    for _ in range(400):
                        q = p.copy()
                        q[~true] = rng.uniform(size=int((~true).sum()))
                        draws.append(bool(np.any(rule(q) & ~true)))
                    exact.append(draws)
                exact = np.array(exact, float).mean(0)  # per draw: the share of runs
                lo, hi = np.quantile(exact, [0.05, 0.95])
                lines.append(f"| {Path(path).name}: {key} | {name} | {len(rows)} | {np.mean(hits):.2f} | "
                             f"{exact.mean():.2f} [{lo:.2f}, {hi:.2f}] | {false / max(confirmed, 1):.3f} of "
                             f"{confirmed} | {found / max(strong, 1):.2f} of {strong} |")
    text = "\n".join(lines)
    (OUT / "rules.md").write_text("# The rule of \"confirmed alone\", on stored records\n\n`python bench/evidence.py "
                                  "rules " + shlex.join(sys.argv[2:]) + "`\n\n" + text + "\n")
    print(text)


def _term_of(env, kind: str, index: int) -> str:
    """The reward term an input of a RandomMDP env enters: "interaction parent", "tanh parent",
    "linear parent", "action" or "non-parent"."""
    u = env.unwrapped
    if kind == "action":
        return "action"
    tanh = {int(i): bool(t) for i, t in zip(u._parents, u._tanh)}
    if index in set(u.interaction or ()):
        return "interaction parent"
    return {True: "tanh parent", False: "linear parent"}.get(tanh.get(index), "non-parent")


TERMS = ("linear parent", "tanh parent", "interaction parent", "action", "non-parent")


def _coverage_by_term(rows: list[dict], at90: bool, envs: dict) -> str:
    """The cells of one row of misses' table: per reward term (``TERMS``) the share of edges whose
    90% interval (a dev row's own interval where ``at90``, else ``low90``, ``high90``) holds the
    true share, of how many, and how many of those missed lie below it; then all edges'."""
    from grd_viz.envs.make import make_env

    known = {**ALL_DRAWS, **DEV_DRAWS, **DEV_INTERACTION}
    count = {t: [0, 0, 0] for t in TERMS}  # edges, missed, of those the interval below the truth
    for r in rows:
        draw = next(d for d in known if r["run"].startswith(d + "-"))
        if draw not in envs:
            kw, T = known[draw]
            envs[draw] = make_env(ENV, kw, T)
        for i, e in enumerate(r["edges"]):
            lo, hi = (e["low"], e["high"]) if at90 else (e["low90"], e["high90"])
            kind = e.get("kind", "action" if i >= envs[draw].unwrapped._A.shape[0] else "state")
            index = e.get("index", i if kind == "state" else i - envs[draw].unwrapped._A.shape[0])
            c = count[_term_of(envs[draw], kind, index)]
            c[0] += 1
            if not lo <= e["true_share"] <= hi:
                c[1] += 1
                c[2] += int(e["true_share"] > hi)
    cells = [f"{1 - m / n:.2f} of {n} ({b} of {m} too low)" if n else "-" for n, m, b in count.values()]
    n, m = sum(c[0] for c in count.values()), sum(c[1] for c in count.values())
    return " | ".join(cells) + f" | {1 - m / max(n, 1):.2f} of {n}"


def misses(a) -> None:
    """The 90% intervals' coverage of the stored records (``--records``: JSON of ``dev`` or
    ``score``; a dev row's intervals where its variant is at level 0.9, a score row's ``low90`` and
    ``high90``), by the reward term each edge enters, with how many of those that miss lie below
    their true share (the interval too low)."""

    if not a.records:
        raise SystemExit("misses: name the records to read with --records FILE.json (of dev or score)")
    for path in a.records:
        if not Path(path).is_file():
            raise SystemExit(f"misses: {path}: no such file; --records takes JSON records of dev or score")
    envs: dict[str, object] = {}
    lines = ["| records | " + " | ".join(TERMS) + " | all |", "|" + " --- |" * (len(TERMS) + 2)]
    for path in a.records:
        data = json.loads(Path(path).read_text())
        if "synthetic" in data:
            data = {k: v["rows"] for k, v in data["synthetic"].items()}
        for key, rows in data.items():
            if a.keys and not any(k in key for k in a.keys):
                continue
            at90 = "level 0.9" in key
            if not at90 and not any("high90" in e for r in rows for e in r["edges"]):
                continue
            lines.append(f"| {Path(path).name}: {key} | " + _coverage_by_term(rows, at90, envs) + " |")
    text = "\n".join(lines)
    (OUT / "misses.md").write_text("# Where the 90% intervals miss, by the reward term an edge enters\n\n"
                                   "`python bench/evidence.py misses " + shlex.join(sys.argv[2:]) + "`\n\n"
                                   "Each cell: the share of those edges whose 90% interval holds the true share "
                                   "(given every other input), of how many; in brackets, of the intervals that "
                                   "miss, how many lie below the true share.\n\n" + text + "\n")
    print(text)


#: The step models of the other inputs the truth is computed with by ``truths``: richer ones can
#: only lower a parent's share given them (a residual given more is never larger).
TRUTH_FORMS = {"the test's step features": (), "+ basis at lags -1, +1": ("lagbasis",),
               "+ z^3": ("lagbasis", "cube"), "+ products of every two": ("lagbasis", "cube", "pairs")}


def truths(a) -> None:
    """Is the bench's true share converged? Each parent's share given the other inputs, computed
    with ever richer step models of them (``TRUTH_FORMS``) and exactly (``exact_shares``), on the
    development draws' episodes (replayed, 4x, policy seed 0): the median ratio to the share the
    bench uses, by reward term."""
    from grd_viz.envs.make import make_env

    if a.held_out:
        return truths_held_out(a)
    ratios: dict[str, list[list[float]]] = {}
    for d, (kw, T) in DEV_DRAWS.items():
        env = make_env(ENV, kw, T)
        buf = dev_episodes(dev_policy(_RandomPolicy, env, d, 0), env, T, 0, 4, "replayed")
        shares = [true_shares(buf, env, m) for m in TRUTH_FORMS.values()]
        shares.append(exact_shares(buf, env, shares[0]))
        for key, base in shares[0].items():
            if base >= 1e-4:  # the shares a test can see at these episodes
                ratios.setdefault(_term_of(env, *key), []).append([s[key] / base for s in shares])
        env.close()
        print(f"{d}: done", flush=True)
    lines = ["| reward term | parents | " + " | ".join(TRUTH_FORMS) + " | exact (Gaussian conditioning) |",
             "|" + " --- |" * (len(TRUTH_FORMS) + 3)]
    for term, r in sorted(ratios.items()):
        med = np.median(np.array(r), 0)
        lines.append(f"| {term} | {len(r)} | " + " | ".join(f"{m:.3f}" for m in med) + " |")
    text = "\n".join(lines)
    (OUT / "truths.md").write_text("# The true share against richer step models of the other inputs\n\n"
                                   "`python bench/evidence.py truths`: the development draws, replayed, 4x, policy "
                                   "seed 0; per reward term, the median ratio of a parent's share given the other "
                                   "inputs to the share the bench uses (parents of share >= 1e-4); the last column the "
                                   "state parents' exact share (`exact_shares`: their law given every other input, "
                                   "Gaussian where the actions are "
                                   "replayed), the actions' the bench's.\n\n" + text + "\n")
    print(text)


def _slug(reading: str) -> str:
    """A reading's name as it appears in the names of its ``candidate`` records."""
    return re.sub(r"[^a-z0-9]+", "-", reading.lower()).strip("-")


def _candidate_rows(slug: str, k: int, tail: str = "") -> dict[str, list[dict]]:
    """A reading's ``candidate`` rows of k x the episodes (``tail``: "-policy" acting on the state),
    every seed's record pooled, by family."""
    parts = [json.loads(f.read_text()) for f in sorted(OUT.glob(f"candidate-{slug}-s*-{k}x{tail}.json"))]
    return {fam: [r for part in parts for r in part.get(fam, [])] for fam in ("plain", "interaction")}


def _same_episodes(command: str, run: Path, shares: list[float], stored: list[float]) -> None:
    """Stop unless the true shares of re-collected episodes equal the stored record's: the same
    seeds must have given the same episodes."""
    if any(abs(a - b) > 1e-6 * b + 1e-12 for a, b in zip(shares, stored)):
        raise SystemExit(f"{command}: {run.name}: the re-collected episodes differ from the record's")


def truths_held_out(a) -> None:
    """``truths --held-out [--variants NAME]``: the 90% and 95% intervals of the stored record's
    (or, with ``--variants``, that reading's rows from ``candidate``) 4x replayed rows
    against the truth given the richest of TRUTH_FORMS, on the same episodes (re-collected from
    each run's policy on score's seeds; the bench's own truth recomputed on them must match the
    record's)."""
    path = OUT / "evidence.json"
    if not path.exists():
        raise SystemExit(f"truths --held-out: no {path}; run `python bench/evidence.py score` first")
    results = json.loads(path.read_text())["synthetic"]
    reading = next((v for v in a.variants if v != "default"), "")
    slug = _slug(reading)
    # a reading's own 4x replayed rows, from `candidate`, in place of the record's
    measured = {(r["draw"], r["seed"]): r for rows in (_candidate_rows(slug, 4).values() if reading else [])
                for r in rows}
    if reading and not measured:
        raise SystemExit(f"truths --held-out --variants {reading!r}: no candidate-{slug}-s*-4x.json; run "
                         f"`python bench/evidence.py candidate --variants '{reading}' --sizes 4` first")
    richest = list(TRUTH_FORMS.values())[-1]
    count: dict[tuple[str, str], list[int]] = {}  # (family, term) -> edges; covered at 90%, 95%: bench's, richer
    for d, family, seed, run, ck in _reached(Path(a.runs), STEPS[0]):
        stored = _rows_of(results, f"{family}: collected 4x, replayed", d, seed)
        if reading:
            stored = [measured[(d, seed)]] if (d, seed) in measured else []
        if not stored:
            continue
        row, episodes = stored[0], _rows_of(results, f"{family}: buffer", d, seed)[0]["episodes"]
        buf = collected(ck, 4 * episodes, collect_seed(seed, 4), "replayed")
        env = _env_of(ck)
        base, rich = true_shares(buf, env), true_shares(buf, env, richest)
        _same_episodes("truths --held-out", run, [base.get((e["kind"], e["index"]), 0.0) for e in row["edges"]],
                       [e["true_share"] for e in row["edges"]])
        for e in row["edges"]:
            key = (e["kind"], e["index"])
            c = count.setdefault((family, _term_of(env, *key)), [0, 0, 0, 0, 0])
            c[0] += 1
            for i, (lo, hi) in enumerate(((e["low90"], e["high90"]), (e["low"], e["high"]))):
                c[1 + 2 * i] += int(lo <= e["true_share"] <= hi)
                c[2 + 2 * i] += int(lo <= rich.get(key, 0.0) <= hi)
        env.close()
        print(f"{run.name}: done", flush=True)
    lines = ["| family | reward term | edges | 90% intervals covering the bench's truth | the truth given the richest "
             "step model | 95% intervals covering the bench's truth | the richer truth |", "|" + " --- |" * 7]
    for fam in ("plain", "interaction", "all"):
        keys = [k for k in count if fam in ("all", k[0])]
        for term in sorted({k[1] for k in keys}) + ["all"]:
            n, *cov = (sum(count[k][i] for k in keys if term in ("all", k[1])) for i in range(5))
            if n:
                lines.append(f"| {fam} | {term} | {n} | " + " | ".join(f"{c / n:.3f}" for c in cov) + " |")
    text = "\n".join(lines)
    rows_of = f"the reading {reading}'s rows measured by `candidate`" if reading else "the stored record's"
    (OUT / f"truths-held-out{'-' + slug if reading else ''}.md").write_text(
        "# The held-out draws' intervals against a richer truth\n\n`python bench/evidence.py truths "
        f"--held-out{' --variants ' + shlex.quote(reading) if reading else ''}`: {rows_of}"
        " 4x replayed rows (90% and 95% intervals as stored), their episodes re-collected; the "
        "truth given the other inputs' step features (the bench's) and given also their basis at lags -1 and +1, "
        "z^3 and the products of every two.\n\n" + text + "\n")
    print(text)


EXACT = OUT / "exact-shares.json"


def _with_truth(row: dict, inputs: list[tuple[str, int]], shares: dict) -> dict:
    """``row`` with each edge's true share that of its input (``inputs``, in the edges' order) in
    ``shares`` (0 for an input it lacks: a non-parent)."""
    return {**row, "edges": [{**e, "true_share": shares.get(x, 0.0)} for e, x in zip(row["edges"], inputs)]}


def _exact_rows(rows: list[dict], store: dict, k: int) -> list[dict]:
    """``rows`` (of k x replayed episodes) with each edge's true share the exact one of ``store``
    (``exact``'s record, keyed "kind:index"), the runs it lacks left out."""
    out = []
    for r in rows:
        shares = store.get(r["run"], {}).get(f"{k}x")
        if shares is not None:
            shares = {(key.split(":")[0], int(key.split(":")[1])): v for key, v in shares.items()}
            out.append(_with_truth(r, [(e["kind"], e["index"]) for e in r["edges"]], shares))
    return out


BOOTSTRAP = 20_000


def _run_bootstrap(rows: list[dict], seed: int = 0) -> tuple[float, float]:
    """The 95% percentile interval of the pooled 90% intervals' coverage, the runs resampled with
    replacement (a run's edges move together, so the runs are the units)."""
    kept = [[e for e in r["edges"] if "high90" in e and math.isfinite(e["high90"])] for r in rows]  # as summarize
    per = np.array([[sum(e["low90"] <= e["true_share"] <= e["high90"] for e in es), len(es)] for es in kept], float)
    if not len(per):
        return math.nan, math.nan
    pick = np.random.default_rng(seed).integers(0, len(per), (BOOTSTRAP, len(per)))
    rates = per[pick, 0].sum(1) / np.maximum(per[pick, 1].sum(1), 1)
    return float(np.percentile(rates, 2.5)), float(np.percentile(rates, 97.5))


def exact_dev(a) -> None:
    """``exact --records dev-X.json ...``: the development records' 4x rows at level 0.9 (replayed,
    ``dev --dev-policy replay``) against the exact share beside the bench's, by reward term; their
    episodes made again from the draw and policy seed (the bench's truth on them checked equal to
    the record's). Writes ``exact-dev.md``."""
    from grd_viz.envs.make import make_env

    known, envs, lines = {**DEV_DRAWS, **DEV_INTERACTION}, {}, []
    for path in a.records:
        if not Path(path).is_file():
            raise SystemExit(f"exact: {path}: no such file; --records takes JSON records of dev")
        data = json.loads(Path(path).read_text())
        keys = [k for k in data if re.match(r"\w+ 4x .*level 0\.9$", k)]
        shares: dict[str, tuple[int, dict, dict]] = {}  # run -> its state dims, the bench's and exact shares
        for run in sorted({r["run"] for k in keys for r in data[k]}):
            draw, seed = run.rsplit("-s", 1)[0], int(run.rsplit("-s", 1)[1])
            kw, T = known[draw]
            env = make_env(ENV, kw, T)
            buf = dev_episodes(dev_policy(_RandomPolicy, env, draw, seed), env, T, seed, 4, "replayed")
            bench = true_shares(buf, env)
            shares[run] = (buf.obs_dim, bench, exact_shares(buf, env, bench))
            env.close()
            print(f"{Path(path).name} {run}: done", flush=True)
        for k in keys:
            rows = {"the bench's": [], "exact": []}
            for r in data[k]:
                d_s, bench, exact = shares[r["run"]]
                inputs = [("state", i) if i < d_s else ("action", i - d_s) for i in range(len(r["edges"]))]
                _same_episodes("exact", Path(r["run"]), [bench.get(x, 0.0) for x in inputs],
                               [e["true_share"] for e in r["edges"]])
                rows["the bench's"].append(_with_truth(r, inputs, bench))
                rows["exact"].append(_with_truth(r, inputs, exact))
            for truth, rs in rows.items():
                lines.append(f"| {Path(path).name}: {k} | {truth} | " + _coverage_by_term(rs, True, envs) + " |")
    text = "\n".join(["| records | truth | " + " | ".join(TERMS) + " | all |", "|" + " --- |" * (len(TERMS) + 3)]
                     + lines)
    (OUT / "exact-dev.md").write_text(
        "# The development draws' 90% intervals against the exact true share\n\n`python bench/evidence.py exact "
        + shlex.join(sys.argv[2:]) + "`: each record's 4x rows at level 0.9 (episodes replayed), their episodes "
        "made again; per reward term the share of edges whose 90% interval holds the truth, of how many (in "
        "brackets, of those that miss, how many lie below it). An action's share is the bench's in both.\n\n"
        + text + "\n")
    print(text)


def exact_all(a) -> None:
    """``exact [--sizes 1 2 4]``: the state parents' exact true shares (``exact_shares``) on the
    stored record's replayed rows, their episodes re-collected on score's seeds (the bench's truth
    on them checked equal to the record's), kept in ``exact-shares.json`` (resumed: a run's size
    done is not done again); then the figures that rest on a truth (recall alone, the intervals'
    coverage) against the bench's truth and the exact one, for the default and for each reading
    ``candidate`` measured on the same episodes."""
    if a.records:
        return exact_dev(a)
    path = OUT / "evidence.json"
    if not path.exists():
        raise SystemExit(f"exact: no {path}; run `python bench/evidence.py score` first")
    results = json.loads(path.read_text())["synthetic"]
    store = json.loads(EXACT.read_text()) if EXACT.exists() else {}
    if not a.sizes or any(k not in SIZES for k in a.sizes):
        raise SystemExit(f"exact: --sizes takes {', '.join(map(str, SIZES))} (the stored record's)")
    for d, family, seed, run, ck in _reached(Path(a.runs), STEPS[0]):
        for k in a.sizes:
            stored = _rows_of(results, f"{family}: collected {k}x, replayed", d, seed)
            if not stored or f"{k}x" in store.get(run.name, {}):
                continue
            episodes = _rows_of(results, f"{family}: buffer", d, seed)[0]["episodes"]
            buf, env = collected(ck, k * episodes, collect_seed(seed, k), "replayed"), _env_of(ck)
            bench = true_shares(buf, env)
            _same_episodes("exact", run, [bench.get((e["kind"], e["index"]), 0.0) for e in stored[0]["edges"]],
                           [e["true_share"] for e in stored[0]["edges"]])
            shares = exact_shares(buf, env, bench)
            env.close()
            # merged into the file as it is now: two processes may fill it with different sizes
            store = json.loads(EXACT.read_text()) if EXACT.exists() else {}
            store.setdefault(run.name, {})[f"{k}x"] = {f"{kind}:{i}": v for (kind, i), v in shares.items()}
            EXACT.with_suffix(f".{os.getpid()}").write_text(json.dumps(store, indent=1))
            EXACT.with_suffix(f".{os.getpid()}").replace(EXACT)
            print(f"{run.name} {k}x: " + ", ".join(f"x{i} {bench[('state', i)]:.2e} -> {v:.2e}"
                                                   for (kind, i), v in shares.items() if kind == "state"), flush=True)
    readings = sorted({m.group(1) for f in OUT.glob("candidate-*.json")
                       if (m := re.fullmatch(r"candidate-(.+)-s\d+-\d+x(-policy)?\.json", f.name))})
    lines = ["| episodes | reading | family | truth | recall alone, share >= 2x floor | 90% intervals that cover | "
             "95% intervals that cover |", "|" + " --- |" * 7]
    terms = ["| reading | truth | " + " | ".join(TERMS) + " | all |", "|" + " --- |" * (len(TERMS) + 3)]
    envs: dict[str, object] = {}
    for k in SIZES:
        for reading in ["default"] + readings:
            by_family = ({fam: results.get(f"{fam}: collected {k}x, replayed", {"rows": []})["rows"]
                          for fam in ("plain", "interaction")} if reading == "default" else _candidate_rows(reading, k))
            by_family["pooled"] = by_family["plain"] + by_family["interaction"]
            for fam, rows in by_family.items():
                exact = _exact_rows(rows, store, k)
                if not exact:
                    continue
                bench = [r for r in rows if r["run"] in {x["run"] for x in exact}]
                for truth, rs in (("the bench's", bench), ("exact", exact)):
                    sm = summarize(rs)
                    lo, hi = _run_bootstrap(rs)
                    lines.append(f"| {k}x ({len(rs)} runs) | {reading} | {fam} | {truth} | "
                                 f"{sm['recall_alone']:.2f} of {sm['strong']} | {sm['coverage90']:.3f} of "
                                 f"{sm['intervals90']} [{lo:.3f}, {hi:.3f}] | {sm['coverage']:.3f} |")
                    if k == 4 and fam == "pooled":
                        terms.append(f"| {reading} | {truth} | " + _coverage_by_term(rs, False, envs) + " |")
    text = ("\n".join(lines) + "\n\nAt 4x replayed, pooled: the 90% intervals' coverage by reward term (in brackets, "
            "of those that miss, how many lie below the truth)\n\n" + "\n".join(terms))
    (OUT / "exact.md").write_text(
        "# The held-out draws against the exact true share\n\n`python bench/evidence.py exact`: on the stored "
        "record's replayed rows (and each reading measured by `candidate` on the same episodes), a state parent's "
        "true share given every other input computed exactly (`exact_shares`: given the replayed actions, the "
        "states of a RandomMDP episode are jointly Gaussian, so a state's law given every other input is known), "
        "beside the bench's (the share given the other inputs' step features: it overstates a share a nonlinear "
        "function of those inputs holds and, fitted on few episodes, can understate one); an action's share is the "
        "bench's in both. Only recall alone and coverage rest on the truth. In brackets the 90% coverage's 95% "
        "interval from resampling the runs (the edges of a run are not independent; percentile bootstrap, "
        f"{BOOTSTRAP} draws).\n\n" + text + "\n")
    print(text)


def candidate(a) -> None:
    """``candidate --variants NAME [--sizes 4] [--seeds S ...] [--actions replayed|policy]``: a
    reading chosen on the development draws, measured once on the held-out draws' episodes
    (``--sizes``: 1x, 2x or 4x a run's, with the policy's actions replayed or acting on the state;
    re-collected on score's seeds, and the bench's truth recomputed on them must equal the stored
    record's, else it stops), its 95% and 90% intervals, beside the stored record's default rows on
    the same episodes. Each seed's, size's and way of acting's runs are kept in
    ``candidate-NAME-sS-Kx[-policy].json``, so two processes can share the draws; the report pools
    every seed there is, row by row."""
    from grd_viz.learn.evidence import EvidenceSettings

    path = OUT / "evidence.json"
    if not path.exists():
        raise SystemExit(f"candidate: no {path}; run `python bench/evidence.py score` first")
    if len(a.variants) != 1 or a.variants[0] not in DEV_VARIANTS or a.variants[0] == "default":
        raise SystemExit(f"candidate: name one reading with --variants, one of {sorted(DEV_VARIANTS)} but default")
    if not set(a.sizes) <= set(SIZES):
        raise SystemExit(f"candidate: --sizes takes {', '.join(map(str, SIZES))} (the stored record's)")
    name = a.variants[0]
    kw = {k: v for k, v in DEV_VARIANTS[name].items() if k != "level"}
    slug = _slug(name)
    stored = json.loads(path.read_text())["synthetic"]
    ways = {"replayed": (", replayed", ""), "policy": ("", "-policy")}  # the record's row, the file's tail
    actions = a.actions or "replayed"
    for seed, k in itertools.product(a.seeds, a.sizes):
        rows: dict[str, list[dict]] = {}
        for d, family, s, run, ck in _reached(Path(a.runs), STEPS[0]):
            old = _rows_of(stored, f"{family}: collected {k}x{ways[actions][0]}", d, s)
            if s != seed or not old:
                continue
            episodes = _rows_of(stored, f"{family}: buffer", d, s)[0]["episodes"]
            buf = collected(ck, k * episodes, collect_seed(s, k), actions)
            got = score_buffer(ck, buf, run.name, s, EvidenceSettings(**kw), level90=True)
            _same_episodes("candidate", run, [e["true_share"] for e in got["edges"]],
                           [e["true_share"] for e in old[0]["edges"]])
            got["draw"], got["seed"] = d, s
            rows.setdefault(family, []).append(got)
            print(f"{run.name} {k}x {actions}: {got['seconds']:.1f} s, confirmed "
                  f"{[e['label'] for e in got['edges'] if e['state'] == 'confirmed']}", flush=True)
        record = OUT / f"candidate-{slug}-s{seed}-{k}x{ways[actions][1]}.json"
        record.write_text(json.dumps(rows, indent=1, default=float))

    def line(label, rs):
        s = summarize(rs)
        return (f"| {label} | {s['runs']} | {s['null_rate']:.3f} ({s['nulls']}) | {s['structured']:.3f} | "
                f"{s['not_calibrated']:.2f} | {s['false_discoveries']:.3f} ({s['confirmed']}) | "
                f"{s['runs_with_nonparent_alone']:.2f} | {s['recall_alone']:.2f} ({s['strong']}) | "
                f"{s['recall_group']:.2f} ({s['parents']}) | {s['coverage']:.3f} ({s['intervals']}) | "
                + (f"{s['coverage90']:.3f} ({s['intervals90']}) |" if s["intervals90"] else "- |"))

    lines = ["| episodes | runs | non-parents p < 0.05 | structured placebos | runs not calibrated "
             "| false discoveries alone | runs with a non-parent alone | recall alone, share >= 2x floor "
             "| group-aware recall | 95% interval coverage | 90% interval coverage |", "|" + " --- |" * 11]
    terms = ["", "Where the 90% intervals hold the true share, by the reward term an edge enters (as `misses`):", "",
             "| episodes | " + " | ".join(TERMS) + " | all |", "|" + " --- |" * (len(TERMS) + 2)]
    envs: dict[str, object] = {}
    for (way, (row, tail)), k in itertools.product(ways.items(), SIZES):
        mine = _candidate_rows(slug, k, tail)
        done = {(r["draw"], r["seed"]) for rs in mine.values() for r in rs}
        base = {fam: [r for r in stored[f"{fam}: collected {k}x{row}"]["rows"] if (r["draw"], r["seed"]) in done]
                for fam in mine}
        for fam in ("plain", "interaction", "pooled"):
            keys = ("plain", "interaction") if fam == "pooled" else (fam,)
            ours, theirs = [r for f in keys for r in mine[f]], [r for f in keys for r in base[f]]
            if ours:
                lines += [line(f"{fam} {k}x {way}, the default (stored)", theirs),
                          line(f"{fam} {k}x {way}, {name}", ours)]
        ours, theirs = mine["plain"] + mine["interaction"], base["plain"] + base["interaction"]
        if ours and way == "replayed":  # the stored rows acting on the state hold no 90% interval
            terms += [f"| {k}x replayed, the default (stored) | " + _coverage_by_term(theirs, False, envs) + " |",
                      f"| {k}x replayed, {name} | " + _coverage_by_term(ours, False, envs) + " |"]
    lines += terms
    mujoco = OUT / f"candidate-{slug}-mujoco.md"
    if a.mujoco or a.collect_mujoco:  # the MuJoCo models' edges, the default and the reading on the same episodes
        sources = [(Path(r).name + " (its buffer)", *_buffer_of(Path(r))) for r in a.mujoco]
        for spec in a.collect_mujoco:
            ckpt_path, n = spec.rsplit(":", 1)
            ck = load_checkpoint(ckpt_path)
            sources.append((f"{Path(ckpt_path).parent.name} ({n} episodes its policy collected acting on the "
                            f"state, seeds 0..)", ck, collected(ck, int(n), 0)))
        out = []
        for label, ck, buf in sources:
            both = [score_buffer(ck, buf, label, 0, EvidenceSettings(**kw_), truth=False) for kw_ in ({}, kw)]
            out += ["", f"## {label}", "", f"| edge | the default: state, p | {name}: state, p |",
                    "| --- | --- | --- |"]
            for e0, e1 in zip(both[0]["edges"], both[1]["edges"]):
                out.append(f"| {e0['label']} | {e0['state']}, {e0['p']:.2g} | {e1['state']}, {e1['p']:.2g} |")
            for tag, row in zip(("the default", name), both):
                out += [f"- {tag}: group {g['id']} ({', '.join(g['members'])}) {g['state']}, p {g['p']:.2g}"
                        for g in row["groups"] if g["state"] == "confirmed"]
                out.append(f"- {tag}: {'calibrated' if row['calibrated'] else 'NOT calibrated'}, "
                           f"{row['seconds']:.1f} s")
        mujoco.write_text("\n".join(out) + "\n")
    text = "\n".join(lines) + ("\n\n" + mujoco.read_text() if mujoco.exists() else "")
    (OUT / f"candidate-{slug}.md").write_text(
        f"# A reading measured once on the held-out draws: {name}\n\n`python bench/evidence.py candidate "
        f"--variants '{name}' --sizes K [--actions policy]`, settings {kw}: the held-out draws' 12k runs, K x "
        "their episodes with the policy's actions replayed (or acting on the state), re-collected on score's "
        "seeds (the same episodes as the stored record's rows, checked by their true shares), beside the stored "
        "default rows of those runs; with `--mujoco RUN` "
        "and `--collect-mujoco CKPT:N`, the MuJoCo models' edges under both on the same episodes.\n\n"
        + text + "\n")
    print(text)


def print_draws(a) -> None:
    for name, (kw, T) in ALL_DRAWS.items():
        print(name, T, json.dumps(kw))


#: The script's subcommands.
COMMANDS = {"train": train_all, "score": score_all, "exact": exact_all, "actions": actions_check,
            "draws": print_draws, "cost": cost, "dev": dev_all, "dev-features": dev_features, "uses": uses_only,
            "rules": rules, "masks": masks, "misses": misses, "truths": truths, "candidate": candidate}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=list(COMMANDS))
    ap.add_argument("--runs", default="runs/evidence", help="where the run folders live (default runs/evidence)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--variants", nargs="*", default=["default"], help="dev: the forms of DEV_VARIANTS to measure")
    ap.add_argument("--sizes", nargs="*", type=int, default=[1, 4],
                    help="dev: episodes, in multiples of a 12k buffer's")
    ap.add_argument("--name", default="dev", help="dev: the name of its output in bench/out/evidence (default dev)")
    ap.add_argument("--features", type=int, default=256, help="dev-features: random ReLU features per candidate")
    ap.add_argument("--inverse", action="store_true",
                    help="dev-features: the known policy's inverse for the candidate instead of random features")
    ap.add_argument("--dev-policy", choices=["network", "linear", "open", "replay"],
                    default="network",
                    help="dev: a random two-layer network (default), a linear map, actions independent of the "
                         "state (open), or the network's actions replayed from its other episodes "
                         "(replay: evaluation.collect's replayed actions) as the policy")
    ap.add_argument("--dev-seeds", nargs="*", type=int, default=[0, 1], help="dev: the policies' seeds")
    ap.add_argument("--dev-draws", choices=["dev", "interaction"], default="dev",
                    help="dev: the development draws (12 plain, 4 with an interaction), or 12 more with an "
                         "interaction")
    ap.add_argument("--only", choices=["4k", "uses", "12k-rest", "12k-default", "12k", "50k"], default=None)
    ap.add_argument("--policies", choices=["12k", "4k"], default="12k",
                    help="score: the 12k runs (their buffers and episodes collected from their policies) or the "
                         "4k runs (episodes collected from their policies only)")
    ap.add_argument("--mujoco", nargs="*", default=[], metavar="RUN", help="MuJoCo run folders with their buffers")
    ap.add_argument("--collect-mujoco", nargs="*", default=[], metavar="CKPT:N",
                    help="MuJoCo checkpoints whose evidence is taken on N episodes of their policy")
    ap.add_argument("--actions", choices=["policy", "replayed"], default=None,
                    help="score: collect with each policy acting on its state (the default; and score the buffers "
                         "and the alternatives too), or add the rows of episodes that replay its actions to the "
                         "stored record; candidate: replayed (the default) or acting on the state")
    ap.add_argument("--records", nargs="*", default=[], help="rules, misses, exact: JSON records of dev or score")
    ap.add_argument("--held-out", action="store_true",
                    help="truths: the stored held-out record's 4x replayed intervals against the richer truth")
    ap.add_argument("--seeds", nargs="*", type=int, default=list(SEEDS),
                    help="candidate: the runs' seeds to measure (the report pools every seed measured; "
                         "none: only the report)")
    ap.add_argument("--keys", nargs="*", default=[],
                    help="rules, misses: only the records' rows whose name holds one of these")
    a = ap.parse_args()
    COMMANDS[a.what](a)


if __name__ == "__main__":
    main()
