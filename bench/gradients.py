"""Why an edge of the learned reward graph is kept or dropped: the data's pull (L_rew) against the
sparsity's pull (L_sp) on each s->r and a->r mask logit, over training, beside the truth.

    python bench/gradients.py [--envs grd_viz/CausalChain-v0 grd_viz/RandomMDP-v0] [--steps 12000]
                              [--seed 0] [--batches 8] [--form default|summed] [--out DIR] [--report]

Each env is one ``grd-viz train`` run (the README's small-env settings) in this process, with the
default L_sp (``--form default``) or the summed, ungated form of absolute weights that a task
outside Table A2 had before relative weights (``--form summed``: HalfCheetah's, CausalChain its
own; bench/fidelity.py's ``summed``). At every evaluation, on ``--batches`` fresh trajectory batches from the run's own
buffer, with the masks sampled as training samples them, it takes the gradient of L_rew and of
L_sp on each edge's logit gap (exists minus absent) through autograd. It reports each edge's
"keep" push -dL/d(gap): positive pushes the edge in, negative out. Adam follows the sign of the
sum, so an edge stays while its data push outweighs the sparsity's pull. The spread over batches
is the data gradient's noise. Writes ``OUT/gradients.json``, ``OUT/gradients.md`` (the last
evaluation per edge) and ``OUT/gradients.html`` / ``.png`` (each edge over training).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from grd_viz.config import TrainConfig  # noqa: E402
from grd_viz.errors import GrdVizError  # noqa: E402
from grd_viz.learn.trainer import train  # noqa: E402
from grd_viz.model.losses import reward_loss, sparsity_loss, sparsity_terms  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def pushes(agent, buffer, batches: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Per s->r / a->r edge: the mean and std over batches of -dL_rew/d(gap), and -dL_sp/d(gap)."""
    with torch.enable_grad():
        return _pushes(agent, buffer, batches, rng)


def _pushes(agent, buffer, batches, rng):
    red, cfg = agent.redistributor, agent.cfg
    logits = red.causal.logits()
    data = {k: [] for k in ("s2r", "a2r")}
    for _ in range(batches):
        traj = buffer.sample_trajectories(cfg.num_trajectories, rng, cfg.reward_loss_form)
        per = {"s2r": traj.valid.shape, "a2r": traj.valid.shape} if cfg.reward_mask_sampling == "step" else {}
        masks = red.causal.sample(cfg.gumbel_tau, per)
        pred = red.reward_model(traj.obs, traj.act, masks["s2r"], masks["a2r"])
        l_rew, _ = reward_loss(pred, traj.valid, traj.returns, cfg.reward_loss_form)
        grads = torch.autograd.grad(l_rew, [logits["s2r"], logits["a2r"]])
        for k, g in zip(("s2r", "a2r"), grads):
            data[k].append(-(g[..., 0] - g[..., 1]).numpy())
    # the gate as the last batch's L_rew left it (L_dyn: not computed here, open)
    terms = sparsity_terms(red.sp, l_rew.detach(), torch.tensor(0.0), traj.target_var, cfg.reward_gate,
                           cfg.dynamics_gate)
    l_sp, _ = sparsity_loss(logits, red.lambdas, red.sp.form, red.sp.reduce, **terms)
    sp = torch.autograd.grad(l_sp, [logits["s2r"], logits["a2r"]])
    out = {}
    for k, g in zip(("s2r", "a2r"), sp):
        d = np.array(data[k])
        out[k] = {"data": d.mean(0), "data_std": d.std(0), "sparsity": -(g[..., 0] - g[..., 1]).detach().numpy(),
                  "p": torch.softmax(logits[k].detach(), -1)[..., 0].numpy()}
    return out


def run(env: str, a, out: Path) -> dict:
    from fidelity import form_config

    form = form_config(a.form, env)
    cfg = TrainConfig(env=env, seed=a.seed, steps=a.steps, warmup_steps=2000, causal_lr=5e-3, eval_every=a.every,
                      checkpoint_every=a.steps, eval_episodes=1, out=str(out / env.replace("/", "_")),
                      progress=False, threads=a.threads, **form)
    live: dict = {}
    rows = []
    rng = np.random.default_rng(1234)

    def on_event(kind, rec):
        if kind == "start":
            live.update(agent=rec["agent"], buffer=rec["buffer"])
        elif kind == "eval":
            p = pushes(live["agent"], live["buffer"], a.batches, rng)
            rows.append({"step": rec["step"], **{k: {m: v.tolist() for m, v in d.items()} for k, d in p.items()}})

    path = train(cfg, on_event=on_event, overwrite=True)
    from grd_viz.learn.runstate import load_checkpoint

    ck = load_checkpoint(path)
    truth = {k: np.asarray(v).astype(bool).tolist() for k, v in ck.env.true_masks.items() if k in ("s2r", "a2r")}
    return {"env": env, "labels": {"s2r": ck.obs_labels, "a2r": ck.act_labels}, "truth": truth, "evals": rows,
            "kept": {k: (ck.masks["greedy"][k].numpy() > 0.5).tolist() for k in ("s2r", "a2r")}}


def table(results: list[dict]) -> str:
    lines = ["| env | edge | true parent | kept at the end | P(edge) | data push (mean ± std over batches) | "
             "sparsity pull | data / sparsity |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        last = r["evals"][-1]
        for k in ("s2r", "a2r"):
            for i, label in enumerate(r["labels"][k]):
                d, s = last[k]["data"][i], last[k]["sparsity"][i]
                lines.append(f"| {r['env']} | {label} | {'yes' if r['truth'][k][i] else ''} | "
                             f"{'yes' if r['kept'][k][i] else ''} | {last[k]['p'][i]:.2f} | "
                             f"{d:+.2e} ± {last[k]['data_std'][i]:.1e} | {s:+.2e} | "
                             f"{abs(d / s) if s else float('inf'):.2f} |")
    return "\n".join(lines)


def plot(results: list[dict], out: Path) -> None:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=len(results), cols=2, subplot_titles=[f"{r['env']}: {k} data push / |sparsity pull|"
                                                                    for r in results for k in ("s2r", "a2r")])
    for row, r in enumerate(results, start=1):
        steps = [e["step"] for e in r["evals"]]
        for col, k in enumerate(("s2r", "a2r"), start=1):
            for i, label in enumerate(r["labels"][k]):
                ratio = [np.arcsinh(e[k]["data"][i] / abs(e[k]["sparsity"][i])) if e[k]["sparsity"][i] else np.nan
                         for e in r["evals"]]
                true = r["truth"][k][i]
                fig.add_trace(go.Scatter(x=steps, y=ratio, mode="lines", name=f"{label}{' (true)' if true else ''}",
                                         line={"color": "#E45756" if true else "#9D9D9D",
                                               "dash": "solid" if r["kept"][k][i] else "dot"},
                                         showlegend=False, hovertemplate=f"{label}<extra></extra>"),
                              row=row, col=col)
            fig.add_hline(y=np.arcsinh(1.0), line={"color": "#333", "width": 1, "dash": "dash"}, row=row, col=col)
            fig.add_hline(y=0.0, line={"color": "#bbb", "width": 1}, row=row, col=col)
    ticks = [-1000, -100, -10, -1, 0, 1, 10, 100, 1000]  # a signed log scale: asinh(ratio), labelled by the ratio
    fig.update_yaxes(tickvals=np.arcsinh(ticks).tolist(), ticktext=[str(t) for t in ticks])
    fig.update_layout(height=330 * len(results), width=1100, template="plotly_white",
                      title="data push / |sparsity pull| per reward edge (signed log scale)<br><sup>red: true parent; "
                            "solid: kept at the end; above the dashed 1, the data outweighs the sparsity</sup>")
    fig.write_html(out / "gradients.html", include_plotlyjs="cdn")
    try:
        from grd_viz.view.figures.static import write_static

        write_static(fig, out / "gradients.png", width=1100, height=330 * len(results), scale=1.0)
    except GrdVizError as e:
        print(f"no PNG: {e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", nargs="+", default=["grd_viz/CausalChain-v0", "grd_viz/RandomMDP-v0"])
    ap.add_argument("--steps", type=int, default=12000)
    ap.add_argument("--every", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batches", type=int, default=8)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--form", choices=("default", "summed"), default="default")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out" / "gradients")
    ap.add_argument("--report", action="store_true", help="only the table and plot, from OUT/gradients.json")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    if a.report:
        results = json.loads((a.out / "gradients.json").read_text())
    else:
        results = [run(env, a, a.out) for env in a.envs]
        (a.out / "gradients.json").write_text(json.dumps(results))
    text = table(results)
    (a.out / "gradients.md").write_text(text + "\n")
    print(text)
    plot(results, a.out)


if __name__ == "__main__":
    main()
