"""What the learned model believes, logged beside each step of a replay (``--dynamics``, and the
edits ``--cut``, ``--add``, ``--set``)."""

from __future__ import annotations

import numpy as np
import rerun as rr

from grd_viz.learn.runstate import Checkpoint
from grd_viz.view import entities as E
from grd_viz.view.beliefs import LearnedModel, dynamics_summary, imagine
from grd_viz.view.replay.options import ReplayOptions
from grd_viz.view.style import DYN_COLORS, EDITED, REDISTRIBUTED, rgb


class Beliefs:
    """What the learned model believes, per step of the replay: phi_dyn's prediction of s_{t+1}
    (and an imagined rollout of H steps from each real s_{kH}, :func:`grd_viz.view.beliefs.imagine`)
    per state dim, and, with edits, the edited model's r~ and prediction. One entity per state
    dim, a scalar batch per row."""

    SERIES = (("actual next state", rgb(DYN_COLORS["actual"])),
              ("predicted (mixture mean)", rgb(DYN_COLORS["predicted"])),
              ("mean - 2 std", (*rgb(DYN_COLORS["predicted"]), 70)), ("mean + 2 std",
                                                                      (*rgb(DYN_COLORS["predicted"]), 70)))

    def __init__(self, agent, ckpt: Checkpoint, opts: ReplayOptions):
        self.model = LearnedModel(agent, ckpt.method)
        self.edited = self.model.edited(opts.edits) if opts.edits else None
        self.dynamics, self.horizon = opts.dynamics, opts.imagine if opts.dynamics else 0
        self.labels = ckpt.obs_labels
        self.what = opts.edits.describe(ckpt.obs_labels, ckpt.act_labels) if opts.edits else ""
        self.start_episode()

    def start_episode(self) -> None:
        self.pending: dict[int, tuple[np.ndarray, float]] = {}  # imagined (s_{t+1}, r~) of the segment under way
        self.rows: list[tuple] = []

    def log_static(self, rec, k: int) -> None:
        if self.edited is not None:
            color = rgb(EDITED)
            rec.log(E.reward(k, "edited"), rr.SeriesLines(names=f"r~ edited: {self.what} (ep {k})", colors=color),
                    static=True)
            rec.log(E.running_sum(k, "edited"), rr.SeriesLines(names=f"sum r~ edited (ep {k})", colors=color),
                    static=True)
        if self.horizon:
            rec.log(E.imagination(k), rr.SeriesLines(
                names=["r~ on the real states", f"r~ on the imagined states (H={self.horizon})"],
                colors=[rgb(REDISTRIBUTED), rgb(DYN_COLORS["imagined"])]), static=True)
        if not self.dynamics:
            return
        names, colors = [n for n, _ in self.SERIES], [c for _, c in self.SERIES]
        if self.horizon:
            names.append(f"imagined ({self.horizon} steps from each real s_{{kH}})")
            colors.append(rgb(DYN_COLORS["imagined"]))
        if self.edited is not None:
            names.append("predicted by the edited model")
            colors.append(rgb(DYN_COLORS["edited"]))
        for label in self.labels:
            rec.log(E.dynamics(label, k), rr.SeriesLines(names=names, colors=colors,
                                                          widths=[1.5, 1.5, 0.8, 0.8] + [1.2] * (len(names) - 4)),
                    static=True)

    def chunk(self, k: int, ts: list[int], rows: dict[str, np.ndarray], learned_r) -> list[dict]:
        """Per row of the chunk (``rows``: its obs, act, next_obs), the values to log (entity ->
        scalar or vector); ``learned_r`` is r~ of the model as learned on these rows."""
        obs, act, nxt = rows["obs"], rows["act"], rows["next_obs"]
        out: list[dict] = [{} for _ in ts]
        pred = self.model.predict(obs, act, t0=ts[0]) if self.dynamics else None
        imagined = [self._imagined(t, obs[row]) for row, t in enumerate(ts)] if self.horizon else None
        edited_r = edited_p = None
        if self.edited is not None:
            edited_r = self.edited.reward(obs, act, t0=ts[0])
            edited_p = self.edited.predict(obs, act, t0=ts[0]) if self.dynamics else None
        for row, v in enumerate(out):
            if edited_r is not None:
                v[E.reward(k, "edited")] = float(edited_r[row])
            if imagined is not None:
                v[E.imagination(k)] = np.array([learned_r[row], imagined[row][1]])
            if pred is None:
                continue
            cols = [nxt[row], pred.mean[row], pred.lower[row], pred.upper[row]]
            if imagined is not None:
                cols.append(imagined[row][0])
            if edited_p is not None:
                cols.append(edited_p.mean[row])
            table = np.stack(cols, axis=1)  # (d_s, series)
            for j, label in enumerate(self.labels):
                v[E.dynamics(label, k)] = table[j]
        self.rows.append((obs, act, nxt, edited_r))
        return out

    def _imagined(self, t: int, real: np.ndarray) -> tuple[np.ndarray, float]:
        """The imagined s_{t+1} and r~ of step t: every H steps a segment of H imagined steps
        starts from the real state (so segments cross the replay's chunks)."""
        if t % self.horizon == 0 or t not in self.pending:
            im = imagine(self.model, real.astype(np.float32), self.horizon, start=t)
            self.pending = {t + h: (im.obs[h + 1], float(im.reward[h])) for h in range(self.horizon)}
        return self.pending.pop(t)

    def end_episode(self, rec, k: int, original_sum: float) -> list[str]:
        """The episode's dynamics summary (logged, and as lines for the terminal)."""
        lines: list[str] = []
        if not self.rows:
            return lines
        if self.dynamics:
            obs, act, nxt = (np.concatenate([r[i] for r in self.rows]) for i in range(3))
            rows = dynamics_summary(self.model, obs, act, nxt, self.labels)
            rec.log(E.DYNAMICS_SUMMARY, rr.TextDocument(self._fit_table(k, rows), media_type="text/markdown"))
            worst = max(rows, key=lambda r: r["nll"])
            inside = float(np.mean([r["inside_band"] for r in rows]))
            lines.append(f"  dynamics: {100 * inside:.1f}% of s_{{t+1}} inside mean ± 2 std, mean NLL "
                         f"{np.mean([r['nll'] for r in rows]):.3f} (worst: {worst['dim']}, NLL {worst['nll']:.3f})")
        if self.edited is not None:
            edited = float(np.concatenate([r[3] for r in self.rows]).sum())
            lines.append(f"  edited ({self.what}): sum r~ {edited:.3f} vs {original_sum:.3f} as learned "
                         f"({edited - original_sum:+.3f})")
            rec.log(E.summary("redistributed_edited"), rr.Scalars(edited))
        self.start_episode()
        return lines

    def _fit_table(self, k: int, rows: list[dict]) -> str:
        text = [f"# Dynamics model, episode {k}\n", "Per state dim over the episode: the mean NLL of the actual "
                "s_{t+1} under phi_dyn's mixture, the RMSE of its mean, and the share of actual values inside "
                "the band mean ± 2 std (in band), and the actual values' std for scale.\n",
                "In the plots: black the actual s_{t+1}, blue phi_dyn's mean, light blue mean ± 2 std"
                + (f", orange the state imagined {self.horizon} steps ahead from each real s_{{kH}}"
                   if self.horizon else "")
                + (", red the edited model's prediction" if self.edited is not None else "") + ".\n",
                "| state dim | NLL | RMSE | std | in band |", "| --- | --- | --- | --- | --- |"]
        text += [f"| {r['dim']} | {r['nll']:.2f} | {r['rmse']:.3g} | {r['actual_std']:.3g} | "
                 f"{100 * r['inside_band']:.0f}% |" for r in rows]
        return "\n".join(text)
