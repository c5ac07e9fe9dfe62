"""Is the learned graph right? The forms of L_sp side by side against the true reward parents.

    python bench/fidelity.py [--envs grd_viz/CausalChain-v0 grd_viz/RandomMDP-v0] [--seeds 0 1]
                             [--forms default authors summed] [--steps 12000] [--jobs 2]
    python bench/fidelity.py --envs HalfCheetah-v5 Hopper-v5 --steps 100000 --eval-every 10000

Forms: ``default`` is ``grd-viz train`` as it is; ``authors`` the authors' code's L_sp (each
group's mean, gated on L_rew <= 1e-4 and L_dyn <= 0.5); ``summed`` the sum over each group's
edges, ungated. A form whose config equals another's runs once and is reported under both.
Each (env, form, seed) is one ``grd-viz train --threads 1`` run in ``OUT/<env>-<form>-s<seed>/``;
a finished run is not run again. For every evaluation it scores the greedy s->r and a->r masks
(from the checkpoint's history) against the truth the env records (grd_viz.envs.truth for the
MuJoCo tasks, ``true_masks`` for the synthetic ones): precision, recall, F1; with corr(r~, r) and
the eval return. It writes ``OUT/fidelity.md`` (the final table), ``fidelity.json`` and
``fidelity.html`` / ``fidelity.png`` (F1 over training).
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
from grd_viz.learn.causal import structure_scores  # noqa: E402
from grd_viz.store.checkpoint import load_checkpoint  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
FORMS = {
    "default": [],
    "authors": ["--sparsity-reduce", "mean", "--sparsity-gate"],
    "summed": ["--sparsity-reduce", "sum", "--no-sparsity-gate"],
}
SYNTHETIC = ["--warmup-steps", "2000", "--causal-lr", "5e-3"]  # the README's small-env settings


def form_args(form: str) -> list[str]:
    """The flags of a form, with the default's own values spelled out (to find equal forms)."""
    from grd_viz.config import TrainConfig

    d = TrainConfig()
    base = {"--sparsity-reduce": d.sparsity_reduce, "gate": d.sparsity_gate}
    args = FORMS[form]
    reduce = args[args.index("--sparsity-reduce") + 1] if "--sparsity-reduce" in args else base["--sparsity-reduce"]
    gate = ("--sparsity-gate" in args) or (base["gate"] and "--no-sparsity-gate" not in args)
    return ["--sparsity-reduce", reduce, "--sparsity-gate" if gate else "--no-sparsity-gate"]


def run_name(env: str, form: str, seed: int) -> str:
    return f"{env.split(':')[-1].replace('/', '_')}-{form}-s{seed}"


def train_one(a, env: str, form: str, seed: int, out: Path) -> str:
    ck = out / "checkpoint.pt"
    if ck.exists():
        try:
            if load_checkpoint(ck).step >= a.steps:
                return "done"
        except GrdVizError:
            pass
    extra = SYNTHETIC if env.startswith("grd_viz/") else []
    cmd = [sys.executable, "-m", "grd_viz.cli", "train", "--env", env, "--seed", str(seed), "--steps", str(a.steps),
           "--eval-every", str(a.eval_every), "--checkpoint-every", str(a.eval_every), "--eval-episodes",
           str(a.eval_episodes), "--threads", "1", "--no-progress", "--out", str(out), *extra, *form_args(form)]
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
    for i, step in enumerate(h["step"].tolist()):
        learned = {k: h["greedy"][k][i].numpy() for k in ("s2r", "a2r")}
        sc = structure_scores(learned, truth)
        rows.append({"step": step, "eval_return": float(h["eval_return"][i]), "corr": float(h["reward_corr"][i]),
                     **{f"{k}_{m}": sc[k][m] for k in ("s2r", "a2r") for m in ("precision", "recall", "f1")},
                     "s2r_kept": [l for l, m in zip(ck.obs_labels, learned["s2r"]) if m],
                     "a2r_kept": [l for l, m in zip(ck.act_labels, learned["a2r"]) if m]})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", nargs="+", default=["grd_viz/CausalChain-v0", "grd_viz/RandomMDP-v0"])
    ap.add_argument("--forms", nargs="+", default=list(FORMS), choices=list(FORMS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--steps", type=int, default=12000)
    ap.add_argument("--eval-every", type=int, default=1000)
    ap.add_argument("--eval-episodes", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "fidelity"))
    ap.add_argument("--report", action="store_true", help="only tabulate the runs already there")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    # a form equal to an earlier one runs once
    runs, alias = {}, {}
    for env in a.envs:
        for seed in a.seeds:
            seen = {}
            for form in a.forms:
                key = tuple(form_args(form))
                if key in seen:
                    alias[(env, form, seed)] = seen[key]
                else:
                    seen[key] = (env, form, seed)
                    runs[(env, form, seed)] = out / run_name(env, form, seed)
    if not a.report:
        t0 = time.time()
        with ThreadPoolExecutor(a.jobs) as pool:
            futures = {k: pool.submit(train_one, a, *k, d) for k, d in runs.items()}
            for k, f in futures.items():
                print(f"{run_name(*k)}: {f.result()} ({time.time() - t0:.0f} s)", flush=True)
    results = {}
    for k in [(e, f, s) for e in a.envs for f in a.forms for s in a.seeds]:
        src = runs.get(k) or runs[alias[k]]
        if (src / "checkpoint.pt").exists():
            results["|".join(map(str, k))] = {"run": src.name, "evals": scores(src / "checkpoint.pt")}
    (out / "fidelity.json").write_text(json.dumps(results, indent=1))
    lines = ["| env | form | seed | step | s->r P / R / F1 | a->r P / R / F1 | corr(r~, r) | eval return | kept s->r | kept a->r |",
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


def _plot(results: dict, out: Path) -> None:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    envs = sorted({k.split("|")[0] for k in results})
    fig = make_subplots(rows=len(envs), cols=2, subplot_titles=[f"{e}: {m} F1" for e in envs for m in ("s->r", "a->r")])
    colors = {"default": "#4C78A8", "authors": "#E45756", "summed": "#54A24B"}
    for key, r in results.items():
        env, form, seed = key.split("|")
        row = envs.index(env) + 1
        steps = [e["step"] for e in r["evals"]]
        for col, m in ((1, "s2r_f1"), (2, "a2r_f1")):
            fig.add_trace(go.Scatter(x=steps, y=[e[m] for e in r["evals"]], mode="lines", name=f"{form} s{seed}",
                                     line={"color": colors[form], "dash": "solid" if seed == "0" else "dot"},
                                     legendgroup=f"{form}{seed}", showlegend=row == 1 and col == 1), row=row, col=col)
    fig.update_yaxes(range=[-0.05, 1.05])
    fig.update_layout(height=300 * len(envs), width=1000, title="reward-parent F1 over training, by form and seed")
    fig.write_html(out / "fidelity.html", include_plotlyjs=True)
    try:
        from grd_viz.view.figures import write_static

        write_static(fig, out / "fidelity.png", width=1000, height=300 * len(envs), scale=1.0)
    except GrdVizError as e:
        print(f"no static plot: {e}")


if __name__ == "__main__":
    main()
