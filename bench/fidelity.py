"""Is the learned graph right? The forms of L_sp side by side against the true reward parents.

    python bench/fidelity.py [--envs grd_viz/CausalChain-v0 grd_viz/RandomMDP-v0] [--seeds 0 1]
                             [--forms default authors summed] [--steps 12000] [--jobs 2]
    python bench/fidelity.py --envs HalfCheetah-v5 Hopper-v5 --steps 100000 --eval-every 10000

    python bench/fidelity.py --held-out --forms default authors   # envs the default was not tuned on

Forms: ``default`` is ``grd-viz train`` as it is (for a task of Table A2 the authors' form; elsewhere
relative weights, summed, ungated: grd_viz.config); ``authors`` the authors' code's L_sp (each
group's mean, gated on L_rew <= 1e-4 and L_dyn <= 0.5, absolute lambdas); ``summed`` the sum over
each group's edges, ungated, absolute lambdas. Outside Table A2 the absolute lambdas are
HalfCheetah's (CausalChain: its own). Forms of equal L_sp run once and are reported under each.
Each (env, form, seed) is one ``grd-viz train --threads 1`` run in ``OUT/<env>-<form>-s<seed>/``;
a finished run is not run again. For every evaluation it scores the greedy s->r and a->r masks
(from the checkpoint's history) against the truth the env records (grd_viz.envs.truth for the
MuJoCo tasks, ``true_masks`` for the synthetic ones): precision, recall, F1; with corr(r~, r) and
the eval return. It writes ``OUT/fidelity.md`` (the final table), ``fidelity.json`` and
``fidelity.html`` / ``fidelity.png`` (F1 over training; a MuJoCo task's s->r recall).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from grd_viz.errors import GrdVizError  # noqa: E402
from grd_viz.learn.runstate import load_checkpoint  # noqa: E402
from grd_viz.model.causal import structure_scores  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FORMS = ("default", "authors", "summed")
SYNTHETIC = ["--warmup-steps", "2000", "--causal-lr", "5e-3"]  # the README's small-env settings
#: Envs the default was not tuned on: RandomMDP draws of other structure seeds, sizes, episode
#: lengths and return scales, fixed before any run was made on them. name -> (env id, kwargs, T)
HELD_OUT = {
    "RandomMDP-s2-d10": ("grd_viz/RandomMDP-v0", {"structure_seed": 2, "state_dims": 10, "action_dims": 4}, 0),
    "RandomMDP-s3-x10-T400": ("grd_viz/RandomMDP-v0", {"structure_seed": 3, "reward_scale": 10.0}, 400),
    "RandomMDP-s4-x0.1-T50": ("grd_viz/RandomMDP-v0", {"structure_seed": 4, "state_dims": 6, "action_dims": 2,
                                                       "reward_scale": 0.1}, 50),
}


def env_spec(name: str) -> tuple[str, dict, int]:
    """(gym id, env kwargs, episode limit) of an --envs entry: a HELD_OUT name or a gym id."""
    return HELD_OUT.get(name, (name, {}, 0))


def absolute_weights(env: str) -> list[float]:
    """The absolute lambdas of the 'authors' and 'summed' forms: Table A2's for its task; elsewhere
    HalfCheetah's (the paper's middle ground), CausalChain its own (grd_viz.config)."""
    from grd_viz.config import (
        DEFAULT_SPARSITY,
        SPARSITY_TABLE_A2,
        SYNTHETIC_SPARSITY,
        task_name,
    )

    name = task_name(env)
    return list(SPARSITY_TABLE_A2.get(name, SYNTHETIC_SPARSITY if name.startswith("CausalChain") else DEFAULT_SPARSITY))


def form_config(form: str, env: str) -> dict:
    """The TrainConfig fields a form sets on ``env``: ``default`` none (the task's own default);
    ``authors`` each group's mean, gated, absolute lambdas; ``summed`` summed, ungated, absolute."""
    if form == "default":
        return {}
    return {"sparsity": tuple(absolute_weights(env)), "sparsity_reduce": "mean" if form == "authors" else "sum",
            "sparsity_gate": form == "authors", "sparsity_scale": "none"}


def form_args(form: str, env: str) -> list[str]:
    """``form_config`` as ``grd-viz train`` flags."""
    c = form_config(form, env)
    if not c:
        return []
    return ["--sparsity", *map(repr, c["sparsity"]), "--sparsity-reduce", c["sparsity_reduce"],
            "--sparsity-gate" if c["sparsity_gate"] else "--no-sparsity-gate", "--sparsity-scale", c["sparsity_scale"]]


def plan(form: str, env: str):
    """The form's L_sp as a run on ``env`` resolves it (equal plans run once)."""
    from grd_viz.config import TrainConfig

    return TrainConfig(env=env, **form_config(form, env)).sparsity_plan


def run_name(env: str, form: str, seed: int) -> str:
    return f"{env.split(':')[-1].replace('/', '_')}-{form}-s{seed}"


def train_one(a, name: str, form: str, seed: int, out: Path) -> str:
    ck = out / "checkpoint.pt"
    if ck.exists():
        try:
            if load_checkpoint(ck).step >= a.steps:
                return "done"
        except GrdVizError:
            pass
    env, kwargs, limit = env_spec(name)
    extra = SYNTHETIC if env.startswith("grd_viz/") else []
    if kwargs:
        extra = [*extra, "--env-kwargs", json.dumps(kwargs)]
    if limit:
        extra = [*extra, "--max-episode-steps", str(limit)]
    cmd = [sys.executable, "-m", "grd_viz.cli", "train", "--env", env, "--seed", str(seed), "--steps", str(a.steps),
           "--eval-every", str(a.eval_every), "--checkpoint-every", str(a.eval_every), "--eval-episodes",
           str(a.eval_episodes), "--threads", "1", "--no-progress", "--out", str(out), *extra, *form_args(form, env)]
    if ck.exists():
        cmd = [sys.executable, "-m", "grd_viz.cli", "train", "--resume", str(ck), "--steps", str(a.steps),
               "--threads", "1", "--no-progress"]
    elif out.exists():
        cmd.append("--overwrite")
    with open(out.parent / f"{out.name}.log", "w") as log:
        r = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
    return "ok" if r.returncode == 0 else f"failed ({r.returncode}; see {out.name}.log)"


def scores(ck_path: Path) -> list[dict]:
    ck = load_checkpoint(ck_path)
    truth = ck.env.true_masks
    h = ck.history
    rows = []
    for i, step in enumerate(h.step.tolist()):
        learned = {k: h.greedy[k][i].numpy() for k in ("s2r", "a2r")}
        sc = structure_scores(learned, truth)
        rows.append({"step": step, "eval_return": float(h.eval_return[i]), "corr": float(h.reward_corr[i]),
                     **{f"{k}_{m}": sc[k][m] for k in ("s2r", "a2r") for m in ("precision", "recall", "f1")},
                     "s2r_kept": [l for l, m in zip(ck.obs_labels, learned["s2r"]) if m],
                     "a2r_kept": [l for l, m in zip(ck.act_labels, learned["a2r"]) if m]})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", nargs="+", default=["grd_viz/CausalChain-v0", "grd_viz/RandomMDP-v0"])
    ap.add_argument("--forms", nargs="+", default=list(FORMS), choices=list(FORMS))
    ap.add_argument("--held-out", action="store_true", help="add the HELD_OUT envs to --envs")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--steps", type=int, default=12000)
    ap.add_argument("--eval-every", type=int, default=1000)
    ap.add_argument("--eval-episodes", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "fidelity"))
    ap.add_argument("--report", action="store_true", help="only tabulate the runs already there")
    ap.add_argument("--score", metavar="DIR", help="only score every run folder under DIR (a sweep's), one line each")
    a = ap.parse_args()
    if a.score:
        return score_folder(Path(a.score))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.held_out:
        a.envs = [*a.envs, *[e for e in HELD_OUT if e not in a.envs]]
    # forms of equal L_sp run once, in the folder of one that has a run already (else the first)
    runs, alias = {}, {}
    for env in a.envs:
        for seed in a.seeds:
            groups: dict = {}
            for form in a.forms:
                groups.setdefault(plan(form, env_spec(env)[0]), []).append(form)
            for forms in groups.values():
                there = [f for f in forms if (out / run_name(env, f, seed) / "checkpoint.pt").exists()]
                lead = (there or forms)[0]
                runs[(env, lead, seed)] = out / run_name(env, lead, seed)
                for f in forms:
                    if f != lead:
                        alias[(env, f, seed)] = (env, lead, seed)
    if not a.report:
        t0 = time.time()
        with ThreadPoolExecutor(a.jobs) as pool:
            futures = {k: pool.submit(train_one, a, *k, d) for k, d in runs.items()}
            for k, f in futures.items():
                print(f"{run_name(*k)}: {f.result()} ({time.time() - t0:.0f} s)", flush=True)
    # the rows of runs asked for now, merged into those of earlier invocations (other envs kept)
    results = json.loads((out / "fidelity.json").read_text()) if (out / "fidelity.json").exists() else {}
    for k in [(e, f, s) for e in a.envs for f in a.forms for s in a.seeds]:
        src = runs.get(k) or runs[alias[k]]
        if (src / "checkpoint.pt").exists():
            results["|".join(map(str, k))] = {"run": src.name, "evals": scores(src / "checkpoint.pt")}
    order = {f: i for i, f in enumerate(FORMS)}
    results = dict(sorted(results.items(), key=lambda kv: (kv[0].split("|")[0], order.get(kv[0].split("|")[1], 9),
                                                            int(kv[0].split("|")[2]))))
    (out / "fidelity.json").write_text(json.dumps(results, indent=1))
    lines = ["| env | form | seed | step | s->r P / R / F1 | a->r P / R / F1 | corr(r~, r) | eval return | kept s->r "
             "| kept a->r |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for key, r in results.items():
        env, form, seed = key.split("|")
        e = r["evals"][-1]
        lines.append(f"| {env} | {form} | {seed} | {e['step']} | {e['s2r_precision']:.2f} / {e['s2r_recall']:.2f} / "
                     f"{e['s2r_f1']:.2f} | {e['a2r_precision']:.2f} / {e['a2r_recall']:.2f} / {e['a2r_f1']:.2f} | "
                     f"{e['corr']:.3f} | {e['eval_return']:.1f} | {', '.join(e['s2r_kept']) or '-'} | "
                     f"{', '.join(e['a2r_kept']) or '-'} |")
    (out / "fidelity.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    _plot(results, out)


def score_folder(folder: Path) -> None:
    """The last evaluation of each run under ``folder`` against its env's truth, as a table."""
    print("| run | step | s->r P / R / F1 | a->r P / R / F1 | corr(r~, r) | kept s->r | kept a->r |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for ck in sorted(folder.glob("*/checkpoint.pt")):
        e = scores(ck)[-1]
        print(f"| {ck.parent.name} | {e['step']} | "
              f"{e['s2r_precision']:.2f} / {e['s2r_recall']:.2f} / {e['s2r_f1']:.2f} | "
              f"{e['a2r_precision']:.2f} / {e['a2r_recall']:.2f} / {e['a2r_f1']:.2f} | {e['corr']:.3f} | "
              f"{', '.join(e['s2r_kept']) or '-'} | {', '.join(e['a2r_kept']) or '-'} |")


def _plot(results: dict, out: Path) -> None:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    envs = sorted({k.split("|")[0] for k in results})
    # a MuJoCo task's label truth bounds s->r precision from below (docs/design.md): plot its recall
    s2r = {e: ("recall", "s2r_recall") if e.endswith("-v5") else ("F1", "s2r_f1") for e in envs}
    fig = make_subplots(rows=len(envs), cols=2, subplot_titles=[t for e in envs for t in
                                                                (f"{e}: s->r {s2r[e][0]}", f"{e}: a->r F1")])
    colors = {"default": "#4C78A8", "authors": "#E45756", "summed": "#54A24B"}
    shown = set()
    for key, r in results.items():
        env, form, seed = key.split("|")
        row = envs.index(env) + 1
        steps = [e["step"] for e in r["evals"]]
        for col, m in ((1, s2r[env][1]), (2, "a2r_f1")):
            fig.add_trace(go.Scatter(x=steps, y=[e[m] for e in r["evals"]], mode="lines", name=f"{form} s{seed}",
                                     line={"color": colors[form], "dash": "solid" if seed == "0" else "dot"},
                                     legendgroup=f"{form}{seed}", showlegend=(form, seed) not in shown),
                          row=row, col=col)
            shown.add((form, seed))
    fig.update_yaxes(range=[-0.05, 1.05])
    fig.update_layout(height=300 * len(envs), width=1000, title="reward-parent F1 (MuJoCo s->r: recall) over training, "
                      "by form and seed (a form equal to the default is drawn over it)")
    fig.write_html(out / "fidelity.html", include_plotlyjs=True)
    try:
        from grd_viz.view.figures.static import write_static

        write_static(fig, out / "fidelity.png", width=1000, height=300 * len(envs), scale=1.0)
    except GrdVizError as e:
        print(f"no static plot: {e}")


if __name__ == "__main__":
    main()
