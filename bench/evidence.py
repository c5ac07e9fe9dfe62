"""Does the evidence of a reward edge mean what it says? Held-out draws, placebos, intervals.

    python bench/evidence.py train [--runs DIR] [--jobs 1] [--only 12k|50k]   # the GRD runs (long)
    python bench/evidence.py score [--runs DIR] [--mujoco RUN ...]             # evidence on their buffers
    python bench/evidence.py cost                                              # one taking on 200k steps

``DRAWS`` are RandomMDP structures drawn once from a fixed seed (``draws()``), before any run was
made on them: 6-12 state dims, 2-4 actions, episodes of 50-400 steps, rewards x0.1 to x10, 2-4
reward parents with parents of their own, 1-2 echo distractors, and weak quadratic or linear
action terms. Nothing was chosen on them. Each draw is trained with the README's small-env flags
(``--warmup-steps 2000 --causal-lr 5e-3``) under both forms of L_sp (``default``: relative
weights; ``authors``: their code's gated mean) for 2 seeds, to 12k steps (the folder is kept as
``<run>@12k``) and then resumed to 50k; and to 12k with ``--reward-edges evidence`` (seed 0), to
compare what the model uses. Runs live under ``--runs`` (default ``runs/evidence``:
buffers are large and not committed); a finished run is not run again.

``score`` takes the evidence (grd_viz.learn.evidence) on every run's saved buffer of the default
form and reports, pooled over the draws and seeds, at each step count:

- the placebos' and the true non-parents' rate of p < 0.05;
- the false discoveries among the confirmed edges;
- recall of the true parents by their true unique share relative to the run's floor (the target:
  edges at least twice the floor);
- the coverage of the 90% intervals of the true unique share: R^2(truth) - R^2(truth without the
  edge), least squares of the buffer's returns on the episode sums of x, tanh(2x), u, u^2 of the
  true parents (bench/identifiability.py's fit; 0 for a non-parent);
- the agreement of the states on one buffer with its rewards scaled x0.1 and x10;
- per state, the share of its edges that are true parents;
- the s->r F1 of the confirmed set beside that of each L_sp form's learned mask, per draw.

``--mujoco RUN`` adds a MuJoCo run folder with its buffer (its label truth, grd_viz.envs.truth).
Writes ``bench/out/evidence/evidence.md`` and ``evidence.json``.

``cost`` measures what one taking costs against the training it interrupts: 200 episodes (200k
steps) of the shipped HalfCheetah model's policy in one buffer, the evidence taken on it three
times, the median beside the time between two evaluations of that model's run (its eval_every
over the median env steps/s of its training records). Writes ``bench/out/evidence/cost.txt``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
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
from grd_viz.learn.evidence import STATES  # noqa: E402
from grd_viz.learn.runstate import load_checkpoint  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "out" / "evidence"
ENV = "grd_viz/RandomMDP-v0"
FORMS = ("default", "authors")
#: the default form with --reward-edges evidence: phi_rew's r~ and the policy state from the confirmed edges
VARIANTS = {"evidence": ["--reward-edges", "evidence"]}
SEEDS = (0, 1)
STEPS = (12_000, 50_000)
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
    return base.with_name(base.name + "@12k") if steps == STEPS[0] else base


def _step_of(ck: Path) -> int:
    try:
        return load_checkpoint(ck).step if ck.exists() else 0
    except GrdVizError:
        return 0


def train_one(runs: Path, draw: str, form: str, seed: int, steps: int) -> str:
    """One run to ``steps``: the 12k run from scratch, the 50k run resumed from a copy of it."""
    out = run_dir(runs, draw, form, seed, steps)
    if _step_of(out / "checkpoint.pt") >= steps:
        return "done"
    kw, T = ALL_DRAWS[draw]
    if steps == STEPS[0] or not (out / "checkpoint.pt").exists():
        if steps != STEPS[0]:  # start the long run from the 12k one
            first = run_dir(runs, draw, form, seed, STEPS[0])
            if _step_of(first / "checkpoint.pt") < STEPS[0]:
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
def _unique_shares(eps, s_true, a_true) -> dict[tuple[str, int], float]:
    """Each true parent's R^2(truth) - R^2(truth without it), in-sample least squares."""
    from identifiability import r2

    full = r2(eps, s_true, a_true)[0]
    out = {("state", i): full - r2(eps, [j for j in s_true if j != i], a_true)[0] for i in s_true}
    out.update({("action", i): full - r2(eps, s_true, [j for j in a_true if j != i])[0] for i in a_true})
    return out


def _buffer_episodes(buf):
    out = []
    for start, length, ret in buf.episodes.values():
        rows = (start + np.arange(length)) % buf.capacity
        out.append((buf.obs[rows].astype(np.float64), buf.act[rows].astype(np.float64),
                    buf.dense[rows].astype(np.float64), float(ret)))
    return out


def _f1(pred: np.ndarray, true: np.ndarray) -> float:
    tp = float(np.sum(pred * true))
    fp, fn = float(np.sum(pred * (1 - true))), float(np.sum((1 - pred) * true))
    return 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 1.0


def score_run(run: Path, scale_check: bool = False) -> dict:
    """The evidence on a run's buffer against its env's truth."""
    from grd_viz.learn import evidence
    from grd_viz.learn.buffer import ReplayBuffer
    from grd_viz.store import runfolder

    ck = load_checkpoint(run / "checkpoint.pt")
    bpath = runfolder.buffer_for(run, ck.step)
    if bpath is None:
        raise SystemExit(f"{run}: no buffer of step {ck.step}")
    buf = ReplayBuffer(ck.config.buffer_size, ck.env.obs_dim, ck.env.act_dim)
    buf.load(bpath)
    t0 = time.perf_counter()
    ev = evidence.take(buf, (ck.obs_labels, ck.act_labels), ck.step, ck.config.seed)
    seconds = time.perf_counter() - t0
    truth = ck.env.true_masks
    s_true, a_true = np.asarray(truth["s2r"], float), np.asarray(truth["a2r"], float)
    shares = _unique_shares(_buffer_episodes(buf), list(np.flatnonzero(s_true)), list(np.flatnonzero(a_true)))
    edges = []
    for e in ev.edges:
        true = bool((s_true if e.kind == "state" else a_true)[e.index])
        share = shares.get((e.kind, e.index), 0.0) if true else 0.0
        edges.append({"kind": e.kind, "label": e.label, "true": true, "state": e.state, "group": e.group, "p": e.p,
                      "effect": e.effect, "low": e.low, "high": e.high, "true_share": share})
    g = ck.masks["greedy"]
    out = {"run": run.name, "step": ck.step, "episodes": ev.episodes, "floor": ev.floor, "seconds": seconds,
           "placebo_p": ev.placebo_p, "group_p": ev.group_p, "edges": edges,
           "f1_evidence": _f1(ev.decided("state"), s_true), "f1_evidence_a": _f1(ev.decided("action"), a_true),
           "f1_learned": _f1(g["s2r"].numpy(), s_true), "f1_learned_a": _f1(g["a2r"].numpy(), a_true)}
    if scale_check:  # the same buffer, its rewards scaled
        agree = []
        for c in (0.1, 10.0):
            scaled = ReplayBuffer(ck.config.buffer_size, ck.env.obs_dim, ck.env.act_dim)
            scaled.load(bpath)
            scaled.episodes = {k: (s0, n, r * c) for k, (s0, n, r) in scaled.episodes.items()}
            other = evidence.take(scaled, (ck.obs_labels, ck.act_labels), ck.step, ck.config.seed)
            agree.append(float(np.mean([a.state == b.state for a, b in zip(ev.edges, other.edges)])))
        out["scale_agreement"] = agree
    return out


def summarize(rows: list[dict]) -> dict:
    """Pooled over runs: the rates, recall by share / floor, coverage, agreement."""
    pl = np.array([p for r in rows for p in r["placebo_p"]])
    edges = [(e, r["floor"]) for r in rows for e in r["edges"]]
    null = np.array([e["p"] for e, _ in edges if not e["true"]])
    confirmed = [e for e, _ in edges if e["state"] == "confirmed"]
    strong = [e for e, f in edges if e["true"] and e["true_share"] >= 2 * f]
    covered = [e["low"] <= e["true_share"] <= e["high"] for e, _ in edges]
    agree = [a for r in rows for a in r.get("scale_agreement", [])]
    bins = {}
    for e, f in edges:
        if e["true"]:
            ratio = e["true_share"] / f if f > 0 else math.inf
            key = "< 0.5" if ratio < 0.5 else "0.5-1" if ratio < 1 else "1-2" if ratio < 2 else "2-10" if ratio < 10 \
                else ">= 10"
            bins.setdefault(key, []).append(e["state"] == "confirmed")
    return {"runs": len(rows), "placebo_rate": float(np.mean(pl < 0.05)) if len(pl) else math.nan, "placebos": len(pl),
            "null_rate": float(np.mean(null < 0.05)) if len(null) else math.nan, "nulls": len(null),
            "false_discoveries": float(np.mean([not e["true"] for e in confirmed])) if confirmed else math.nan,
            "confirmed": len(confirmed),
            "recall_2x_floor": float(np.mean([e["state"] == "confirmed" for e in strong])) if strong else math.nan,
            "strong": len(strong), "coverage": float(np.mean(covered)) if covered else math.nan, "edges": len(covered),
            "scale_agreement": float(np.mean(agree)) if agree else math.nan,
            "recall_by_share": {k: (float(np.mean(v)), len(v)) for k, v in sorted(bins.items())},
            # per state: how many edges, and the share of them that are true parents (not significant
            # is not absent: what the names of the states rest on)
            "by_state": {st: (len(v), float(np.mean(v)) if v else math.nan) for st in STATES
                         for v in [[e["true"] for e, _ in edges if e["state"] == st]]},
            "f1_evidence": float(np.mean([r["f1_evidence"] for r in rows])),
            "f1_learned": float(np.mean([r["f1_learned"] for r in rows])),
            "seconds": float(np.mean([r["seconds"] for r in rows]))}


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
        if _step_of(learned / "checkpoint.pt") < STEPS[0] or _step_of(decided / "checkpoint.pt") < STEPS[0]:
            continue
        a, b = load_checkpoint(learned / "checkpoint.pt"), load_checkpoint(decided / "checkpoint.pt")
        s_true = np.asarray(a.env.true_masks["s2r"], float)
        # the confirmed set it trained with last, read raw: "confirmed" is named so in every version
        stored = torch.load(decided / "checkpoint.pt", weights_only=True)["evidence"]["edges"]
        used = [e["state"] == "confirmed" for e in stored if e["kind"] == "state"]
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


def score_all(a) -> None:
    runs = Path(a.runs)
    OUT.mkdir(parents=True, exist_ok=True)
    results: dict = {"synthetic": {}, "mujoco": {}}
    for n in STEPS:
        rows = []
        for d in DRAWS:
            for seed in SEEDS:
                run = run_dir(runs, d, "default", seed, n)
                authors = run_dir(runs, d, "authors", seed, n)
                if _step_of(run / "checkpoint.pt") < n:
                    continue
                row = score_run(run, scale_check=(seed == 0))
                if _step_of(authors / "checkpoint.pt") >= n:
                    g = load_checkpoint(authors / "checkpoint.pt").masks["greedy"]
                    truth = load_checkpoint(run / "checkpoint.pt").env.true_masks
                    row["f1_authors"] = _f1(g["s2r"].numpy(), np.asarray(truth["s2r"], float))
                row["draw"], row["seed"] = d, seed
                rows.append(row)
                print(f"{run.name}: {row['episodes']} episodes, F1 evidence {row['f1_evidence']:.2f} learned "
                      f"{row['f1_learned']:.2f} authors {row.get('f1_authors', float('nan')):.2f}, floor "
                      f"{row['floor']:.1e}, {row['seconds']:.1f} s", flush=True)
        if rows:
            results["synthetic"][str(n)] = {"rows": rows, "summary": summarize(rows)}
    for run in a.mujoco:
        results["mujoco"][Path(run).name] = score_run(Path(run))
    results["uses"] = compare_uses(runs)
    (OUT / "evidence.json").write_text(json.dumps(results, indent=1))
    (OUT / "evidence.md").write_text(report(results))
    print(report(results))


def report(results: dict) -> str:
    lines = ["# Evidence of the reward edges on held-out draws", "",
             "`python bench/evidence.py score`: the evidence on the saved buffers of the default form's runs "
             "(10 RandomMDP draws, 2 seeds; each row pools them).", "",
             "| steps | runs | placebos p < 0.05 | non-parents p < 0.05 | false discoveries among confirmed | "
             "recall, share >= 2x floor | 90% interval coverage | same state at x0.1, x10 | s->r F1: evidence / "
             "learned (default form) | seconds per taking |", "|" + " --- |" * 10]
    for n, r in results["synthetic"].items():
        s = r["summary"]
        lines.append(f"| {n} | {s['runs']} | {s['placebo_rate']:.3f} ({s['placebos']}) | {s['null_rate']:.3f} "
                     f"({s['nulls']}) | {s['false_discoveries']:.3f} ({s['confirmed']}) | {s['recall_2x_floor']:.2f} "
                     f"({s['strong']}) | {s['coverage']:.2f} ({s['edges']}) | {s['scale_agreement']:.3f} | "
                     f"{s['f1_evidence']:.2f} / {s['f1_learned']:.2f} | {s['seconds']:.1f} |")
    for n, r in results["synthetic"].items():
        lines += ["", f"Recall of the true parents by their true unique share over the run's floor, at {n} steps: "
                  + ", ".join(f"{k}: {v[0]:.2f} ({v[1]})" for k, v in r["summary"]["recall_by_share"].items()), "",
                  "Share of true parents among the edges of each state: "
                  + ", ".join(f"{k} {v[1]:.2f} ({v[0]})" for k, v in r["summary"]["by_state"].items()), "",
                  "| draw | seed | episodes | floor | s->r F1 evidence | learned (default) | learned (authors) | "
                  "confirmed s->r | a->r group p |", "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for row in r["rows"]:
            conf = ", ".join(e["label"] for e in row["edges"] if e["kind"] == "state" and e["state"] == "confirmed")
            lines.append(f"| {row['draw']} | {row['seed']} | {row['episodes']} | {row['floor']:.1e} | "
                         f"{row['f1_evidence']:.2f} | {row['f1_learned']:.2f} | {row.get('f1_authors', math.nan):.2f} "
                         f"| "
                         f"{conf or '-'} | {row['group_p']:.2g} |")
    u = results.get("uses", {"rows": []})
    if u["rows"]:
        lines += ["", "## What the model uses: the masks as learned or the edges the evidence confirms",
                  "", f"Seed 0, 12k steps, the default L_sp, `--reward-edges learned` against `--reward-edges "
                      f"evidence`; "
                  f"return and corr(r~, r) are the means of the last 3 evaluations (2 episodes each). Over "
                  f"{len(u['rows'])} draws, the return with the evidence's edges differs from the learned masks' by "
                  f"a median {u['relative_return']:+.1%} (90% bootstrap interval over draws "
                  f"{u['relative_return_90'][0]:+.1%} to {u['relative_return_90'][1]:+.1%}): higher by more than 2% "
                  f"on {u['wins']}, within 2% on {u['ties']}, lower on {u['losses']}; corr(r~, r) by a median "
                  f"{u['corr_difference']:+.3f}; the s->r F1 of what phi_rew reads is {u['f1_evidence']:.2f} "
                  f"against {u['f1_learned']:.2f} (means).", "",
                  "| draw | return: learned | evidence | corr(r~, r): learned | evidence | s->r F1: learned | evidence "
                  "|",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in u["rows"]:
            lines.append(f"| {r['draw']} | {r['return_learned']:.1f} | {r['return_evidence']:.1f} | "
                         f"{r['corr_learned']:.3f} | {r['corr_evidence']:.3f} | {r['f1_learned']:.2f} | "
                         f"{r['f1_evidence']:.2f} |")
    for name, row in results["mujoco"].items():
        lines += ["", f"## {name} (step {row['step']}, {row['episodes']} episodes, floor {row['floor']:.1e}, "
                  f"a->r group p {row['group_p']:.2g})", "", "| edge | label truth | state | effect [90%] | p |",
                  "| --- | --- | --- | --- | --- |"]
        for e in row["edges"]:
            lines.append(f"| {e['label']} | {'parent' if e['true'] else '-'} | {e['state']}"
                         f"{' (group)' if e['group'] else ''} | {e['effect']:.2e} [{e['low']:.2e}, {e['high']:.2e}] | "
                         f"{e['p']:.2g} |")
    return "\n".join(lines) + "\n"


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["train", "score", "draws", "cost"])
    ap.add_argument("--runs", default="runs/evidence", help="where the run folders live (default runs/evidence)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--only", choices=["12k-default", "12k", "50k"], default=None)
    ap.add_argument("--mujoco", nargs="*", default=[], metavar="RUN", help="MuJoCo run folders with their buffers")
    a = ap.parse_args()
    if a.what == "draws":
        for name, (kw, T) in ALL_DRAWS.items():
            print(name, T, json.dumps(kw))
    elif a.what == "train":
        train_all(a)
    elif a.what == "cost":
        cost(a)
    else:
        score_all(a)


if __name__ == "__main__":
    main()
