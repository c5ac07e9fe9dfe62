"""Learning benchmark: the redistribution methods side by side on one task and budget.

    python bench/learning.py --env HalfCheetah-v5 --steps 100000 --seeds 0 1 \
        --methods grd rrd-unbiased ircr sac-delayed sac-dense [--cpus-per-trial 1] [--out bench/out/learning]

The runs are a sweep on grd-viz's sweep engine (Ray: ``pip install -e ".[sweep]"``; ``--address``
joins a cluster): each (method, seed) is one ``grd-viz train`` run in ``OUT/<env>-<method>-s<seed>/``
(metrics.jsonl, checkpoint.pt), as many at once as the cores hold ``--cpus-per-trial`` each. Stopping
and starting again is safe: a finished run (its checkpoint at --steps) is skipped, an unfinished one
resumes from its last checkpoint, a missing one starts. The dashboard opens OUT as a sweep.
When every run is done (or with ``--report`` at any time) it writes ``results.md`` (mean and spread
of the final eval return per method), ``results.json`` and ``curves.html`` (+ ``curves.png`` when
a static export works here). ``--ship METHOD...`` copies each method's best finished run into
``models/`` (how the shipped comparison models are made); ``--readme README.md`` puts the table
between the file's ``learning:start`` / ``learning:end`` markers.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from grd_viz.errors import GrdVizError  # noqa: E402
from grd_viz.learn.runstate import load_checkpoint  # noqa: E402
from grd_viz.store.atomic import write_atomic  # noqa: E402
from grd_viz.sweep.engine import run_sweep  # noqa: E402
from grd_viz.sweep.spec import SweepSpec, parse_assignment, run_name  # noqa: E402
from grd_viz.view.catalog import read_metrics  # noqa: E402


def run_dir(out: Path, env: str, method: str, seed: int) -> Path:
    return out / run_name(env, method, seed)


def state(d: Path, steps: int) -> tuple[str, int]:
    ck = d / "checkpoint.pt"
    if not ck.exists():
        return "new", 0
    try:
        step = load_checkpoint(ck).step
    except GrdVizError:
        return "new", 0
    return ("done" if step >= steps else "resume"), step


IRCR = {"buffer_size": 300_000, "tau": 0.001, "batch_size": 512}  # the settings RRD's code ran IRCR with


def spec(a) -> SweepSpec:
    """The benchmark as a sweep: one trial per (method, seed), the same folders as always."""
    config = {"steps": a.steps, "eval_every": a.eval_every, "checkpoint_every": a.eval_every}
    config.update(parse_assignment(t) for t in a.set)
    return SweepSpec(envs=[a.env], methods=a.methods, seeds=a.seeds, out=a.out.resolve(), config=config,
                     per_method={"ircr": IRCR} if "ircr" in a.methods else {}, cpus_per_trial=a.cpus_per_trial)


def run_all(a) -> None:
    """Every unfinished run on the sweep engine (Ray): finished runs are skipped, unfinished ones
    resume from their checkpoints."""
    try:
        states = run_sweep(spec(a), a.address)
    except GrdVizError as e:
        raise SystemExit(f"bench/learning.py: {e}") from None
    failed = [s.trial.name for s in states if s.status == "failed"]
    if failed:
        print(f"failed: {', '.join(failed)} (each has a train.log); run again to resume them", flush=True)


# What the paper reports (read off its main results figure: 5 seeds, MuJoCo v2 tasks).
PAPER = {
    "HalfCheetah": {"budget": "3M steps, v2", "grd": "~15.2k", "rrd": "~12.6k", "rrd-unbiased": "~10.8k",
                    "ircr": "~7.6k"},
    "Ant": {"budget": "3M steps, v2", "grd": "~6.2k", "rrd": "~3.8k", "rrd-unbiased": "~5.8k", "ircr": "~0.4k"},
    "Walker2d": {"budget": "~2.3M steps, v2", "grd": "~5.7k", "rrd": "~5.5k", "rrd-unbiased": "~5.1k", "ircr": "~4.7k"},
    "Hopper": {"budget": "1.5M steps, v2", "grd": "~3.3k", "rrd": "~3.3k", "rrd-unbiased": "~2.9k", "ircr": "~3.2k"},
    "Swimmer": {"budget": "1M steps, v2", "grd": "~340", "rrd": "~310", "rrd-unbiased": "~250", "ircr": "~130"},
    "Reacher": {"budget": "2M steps, v2", "grd": "~-25", "rrd": "~-40", "rrd-unbiased": "~-80", "ircr": "~-350"},
}


def task_name(env: str) -> str:
    """'HalfCheetah' for 'HalfCheetah-v5' (and for 'module:HalfCheetah-v5'): the paper's task name."""
    return env.split(":")[-1].split("-v")[0]


def train_seconds(records: list[dict]) -> float:
    """Training time of a run, summed over its logging intervals (steps / steps-per-second), so
    that the time a run spent stopped between sessions does not count; evaluations excluded."""
    total, last = 0.0, 0
    for r in records:
        if r.get("kind") == "train" and r.get("sps"):
            total += (r["step"] - last) / r["sps"]
            last = r["step"]
    return total


def comparison(results: dict, curves_by: dict) -> str:
    """The target's check (GRD above RRD, IRCR and sac-delayed), at the last step every run
    being compared has reached, so that unfinished runs are compared fairly."""
    others = [m for m in ("rrd", "rrd-unbiased", "ircr", "sac-delayed", "sac-dense") if m in results]
    common = min(x[-1] for m in ["grd", *others] for x, _ in curves_by[m])
    at = {m: float(np.mean([dict(zip(x, y)).get(common, np.nan) for x, y in curves_by[m]]))
          for m in ["grd", *others]}
    baselines = [m for m in others if m != "sac-dense"]
    above = [m for m in baselines if at["grd"] > at[m]]
    text = (f"At step {common} (the last all runs reached), mean eval return: "
            + ", ".join(f"{m} {v:.0f}" for m, v in at.items())
            + f". GRD is above {len(above)} of {len(baselines)} baselines"
            + (f" ({', '.join(above)})" if above else "") + ".")
    return text


def report(a) -> None:
    import plotly.graph_objects as go

    results, fig, curves_by = {}, go.Figure(), {}
    colors = {"grd": "#E45756", "rrd": "#4C78A8", "rrd-unbiased": "#72B7B2", "ircr": "#F58518",
              "sac-delayed": "#9D9D9D", "sac-dense": "#54A24B"}
    for method in a.methods:
        finals, curves = [], []
        for seed in a.seeds:
            d = run_dir(a.out, a.env, method, seed)
            records = read_metrics(d)
            ev = [r for r in records if r.get("kind") == "eval"]
            if not ev:
                continue
            curves.append(([r["step"] for r in ev], [r["eval_return"] for r in ev]))
            finals.append({"seed": seed, "step": ev[-1]["step"], "finished": ev[-1]["step"] >= a.steps,
                           "return": ev[-1]["eval_return"], "corr": ev[-1].get("reward_corr"),
                           "train_s": train_seconds(records)})
        if not finals:
            continue
        curves_by[method] = curves
        done = [f for f in finals if f["finished"]]
        rets = np.array([f["return"] for f in done]) if done else np.array([np.nan])
        results[method] = {"runs": finals, "done": len(done), "mean": float(rets.mean()), "std": float(rets.std()),
                           "min": float(rets.min()), "max": float(rets.max())}
        for i, (x, y) in enumerate(curves):
            fig.add_trace(go.Scatter(x=x, y=y, mode="lines", name=f"{method} s{finals[i]['seed']}",
                                     line={"color": colors.get(method),
                                           "dash": ("solid", "dot", "dash", "dashdot")[i % 4]},
                                     legendgroup=method, opacity=0.85))
    fig.update_layout(title=f"{a.env}: eval return (deterministic policy, dense reward) over training",
                      xaxis_title="environment steps", yaxis_title="return", template="plotly_white")
    a.out.mkdir(parents=True, exist_ok=True)
    fig.write_html(a.out / "curves.html", include_plotlyjs="cdn")
    try:
        from grd_viz.view.figures.static import write_static

        write_static(fig, a.out / "curves.png", width=900, height=500)
    except GrdVizError as e:
        print(f"no PNG: {e}")
    paper = PAPER.get(task_name(a.env), {})
    lines = [f"| method | eval return at {a.steps} steps (mean ± std over finished seeds) | per seed | corr(r~, r) | "
             f"training time per run | paper, {paper.get('budget', '-')} |",
             "| --- | --- | --- | --- | --- | --- |"]
    for m, r in results.items():
        per_seed = ", ".join(f"s{f['seed']}: {f['return']:.0f}" + ("" if f["finished"] else
                                                                  f" (at {f['step'] // 1000}k, running)")
                             for f in r["runs"])
        done = [f for f in r["runs"] if f["finished"]]
        corr = [f["corr"] for f in done if f.get("corr") is not None]
        corr_s = f"{np.mean(corr):.2f}" if corr else "-"
        hours = [f["train_s"] / 3600 for f in done if f.get("train_s")]
        time_s = f"{np.mean(hours):.2f} h" if hours else "-"
        mean = f"{r['mean']:.0f} ± {r['std']:.0f} ({r['done']} of {len(a.seeds)})" if r["done"] else "not finished"
        lines.append(f"| {m} | {mean} | {per_seed} | {corr_s} | {time_s} | {paper.get(m, '-')} |")
    if "grd" in results:
        lines += ["", comparison(results, curves_by)]
    table = "\n".join(lines)
    (a.out / "results.md").write_text(table + "\n")
    (a.out / "results.json").write_text(json.dumps({"env": a.env, "steps": a.steps, "results": results}, indent=1))
    if a.readme is not None:
        if not a.readme.is_file():
            raise SystemExit(f"--readme {a.readme}: no such file; give the README to put the table in")
        text = a.readme.read_text()
        start, end = "<!-- learning:start -->", "<!-- learning:end -->"
        if start not in text or end not in text:
            raise SystemExit(f"--readme {a.readme}: no {start} ... {end} markers to put the table between; add them")
        head, rest = text.split(start, 1)
        write_atomic(a.readme, f"{head}{start}\n{table}\n{end}{rest.split(end, 1)[1]}".encode())
        print(f"{a.readme}: table updated")
    print(table)


def ship(a, methods: list[str], models: Path) -> None:
    """Copy each method's best finished run (highest final eval return) into
    ``models/<env>-<method>-s<seed>/`` (checkpoint.pt and metrics.jsonl, not the buffer)."""
    for method in methods:
        best = None
        for seed in a.seeds:
            d = run_dir(a.out, a.env, method, seed)
            how, step = state(d, a.steps)
            ev = [r for r in read_metrics(d) if r.get("kind") == "eval"] if how == "done" else []
            if ev and (best is None or ev[-1]["eval_return"] > best[1]):
                best = (d, ev[-1]["eval_return"], seed)
        if best is None:
            print(f"ship {method}: no finished run yet")
            continue
        d, ret, seed = best
        dest = models / f"{task_name(a.env)}-{method}-s{seed}"
        dest.mkdir(parents=True, exist_ok=True)
        for name in ("checkpoint.pt", "metrics.jsonl"):  # atomically: a killed copy leaves the old file
            write_atomic(dest / name, (d / name).read_bytes())
        print(f"ship {method}: {d.name} (final eval return {ret:.0f}) -> {dest}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="HalfCheetah-v5")
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--methods", nargs="+", default=["grd", "rrd-unbiased", "ircr", "sac-delayed", "sac-dense"])
    ap.add_argument("--eval-every", type=int, default=10_000)
    ap.add_argument("--cpus-per-trial", type=float, default=1.0,
                    help="CPUs per run (runs at once: cores / this; threads per run: max(1, int(this)))")
    ap.add_argument("--address", default=None, help="a Ray cluster to run on (default: a local Ray)")
    ap.add_argument("--out", type=Path, default=Path("bench/out/learning"))
    ap.add_argument("--report", action="store_true", help="only write the table and figure from what exists")
    ap.add_argument("--readme", type=Path,
                    help="also put the table between the learning:start/end markers of this file")
    ap.add_argument("--ship", nargs="+", metavar="METHOD", default=[],
                    help="copy these methods' best finished runs into --models (and do nothing else)")
    ap.add_argument("--models", type=Path, default=Path("models"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a config field for every run, e.g. --set eval_episodes=5; repeatable")
    a = ap.parse_args()
    if a.ship:
        ship(a, a.ship, a.models)
        return
    if not a.report:
        run_all(a)
    report(a)


if __name__ == "__main__":
    main()
