"""Structure recovery on the synthetic env: GRD's learned masks against the truth over training,
and tigramite's PCMCI on the same transitions for the dynamics masks (PCMCI cannot see r_t: the
learner only ever gets the episode's return, which is GRD's point).

    python bench/causal.py [--steps 6000] [--every 1000] [--seed 0] [--alpha 0.01]

Trains GRD on grd_viz/CausalChain-v0 (evaluating every ``--every`` steps, so the checkpoint's
history holds the masks over training), then for each of those steps runs PCMCI (ParCorr, tau 1)
on the first n transitions of the run's replay buffer. Prints a table of F1 and structural Hamming
distance (SHD) of C^{s->s}, C^{a->s}, c^{s->r}, c^{a->r}. Targets: GRD's dynamics-mask F1 at least
PCMCI's; GRD's reward-mask F1 >= 0.95. Needs the [bench] extra (``pip install -e ".[bench]"``).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from grd_viz.config import TrainConfig  # noqa: E402
from grd_viz.envs.synthetic import CausalChainEnv  # noqa: E402
from grd_viz.learn.runstate import load_checkpoint  # noqa: E402
from grd_viz.learn.trainer import train  # noqa: E402
from grd_viz.model.causal import structure_scores  # noqa: E402
from grd_viz.store.runfolder import buffer_path  # noqa: E402


def pcmci_masks(obs: np.ndarray, act: np.ndarray, ep_id: np.ndarray, alpha: float) -> dict[str, np.ndarray]:
    """C^{s->s} (d_s, d_s) and C^{a->s} (d_a, d_s) from PCMCI: a lag-1 link into a state variable
    with p < alpha. Each episode is one realisation (no links across episode boundaries)."""
    from tigramite import data_processing as pp
    from tigramite.independence_tests.parcorr import ParCorr
    from tigramite.pcmci import PCMCI

    d_s, d_a = obs.shape[1], act.shape[1]
    data = {}
    for k, e in enumerate(np.unique(ep_id)):
        rows = ep_id == e
        if rows.sum() >= 3:
            data[k] = np.concatenate([obs[rows], act[rows]], axis=1)  # action at t acts on state at t+1
    frame = pp.DataFrame(data, analysis_mode="multiple",
                         var_names=[f"s{i}" for i in range(d_s)] + [f"a{k}" for k in range(d_a)])
    n = d_s + d_a
    # links only into states (actions are chosen, not caused), at lag 1
    links = {j: ({(i, -1): "-?>" for i in range(n)} if j < d_s else {}) for j in range(n)}
    pcmci = PCMCI(dataframe=frame, cond_ind_test=ParCorr(), verbosity=0)
    res = pcmci.run_pcmci(tau_min=1, tau_max=1, pc_alpha=None, alpha_level=alpha, link_assumptions=links)
    graph = res["graph"]  # (n, n, tau_max + 1): "-->" marks a link i(t-1) -> j(t)
    g = graph[:, :, 1] == "-->"
    return {"s2s": g[:d_s, :d_s].astype(int), "a2s": g[d_s:, :d_s].astype(int)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--every", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--alpha", type=float, default=0.01)
    ap.add_argument("--out", default="bench/out/causal")
    a = ap.parse_args()
    truth = CausalChainEnv.true_masks()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = TrainConfig(env="grd_viz/CausalChain-v0", steps=a.steps, seed=a.seed, warmup_steps=1000,
                          eval_every=a.every,
                          eval_episodes=2, checkpoint_every=a.steps, causal_lr=5e-3, hidden=64, out=f"{tmp}/run",
                          progress=False)
        t = time.perf_counter()
        ckpt = load_checkpoint(train(cfg))
        t_grd = time.perf_counter() - t
        z = np.load(buffer_path(Path(tmp) / "run", ckpt.step))
        obs, act, ep_id = z["obs"], z["act"], z["ep_id"]
    h = ckpt.history
    rows = []
    t_pcmci = 0.0
    for idx, step in enumerate(h.step.tolist()):
        learned = {k: (h.probs[k][idx].float().numpy() > 0.5).astype(int) for k in ("s2r", "a2r", "s2s", "a2s")}
        grd = structure_scores(learned, truth)
        t = time.perf_counter()
        pc = structure_scores(pcmci_masks(obs[:step], act[:step], ep_id[:step], a.alpha), truth)
        t_pcmci += time.perf_counter() - t
        rows.append({"step": step, **{f"grd_{k}_{m}": v[m] for k, v in grd.items() for m in ("f1", "shd")},
                     **{f"pcmci_{k}_{m}": v[m] for k, v in pc.items() for m in ("f1", "shd")}})
    head = ("| step | GRD F1 s→s | PCMCI F1 s→s | GRD SHD s→s | PCMCI SHD s→s | GRD F1 a→s | PCMCI F1 a→s "
            "| GRD F1 s→r | GRD SHD s→r | GRD F1 a→r |")
    lines = [head, "|" + " --- |" * 10]
    for r in rows:
        lines.append(f"| {r['step']} | {r['grd_s2s_f1']:.2f} | {r['pcmci_s2s_f1']:.2f} | {r['grd_s2s_shd']} | "
                     f"{r['pcmci_s2s_shd']} | {r['grd_a2s_f1']:.2f} | {r['pcmci_a2s_f1']:.2f} | {r['grd_s2r_f1']:.2f} "
                     f"| "
                     f"{r['grd_s2r_shd']} | {r['grd_a2r_f1']:.2f} |")
    table = "\n".join(lines)
    print(table)
    last = rows[-1]
    print(f"\nGRD trained {a.steps} steps in {t_grd:.0f} s; PCMCI ran {len(rows)} times in {t_pcmci:.1f} s (alpha "
          f"{a.alpha}).")
    print(f"final: dynamics F1 GRD {last['grd_s2s_f1']:.2f} vs PCMCI {last['pcmci_s2s_f1']:.2f} "
          f"(target GRD >= PCMCI: {'met' if last['grd_s2s_f1'] >= last['pcmci_s2s_f1'] else 'NOT met'}); "
          f"reward F1 s→r {last['grd_s2r_f1']:.2f}, a→r {last['grd_a2r_f1']:.2f} (target >= 0.95: "
          f"{'met' if min(last['grd_s2r_f1'], last['grd_a2r_f1']) >= 0.95 else 'NOT met'})")
    (out / "causal.md").write_text(table + "\n")
    (out / "causal.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
