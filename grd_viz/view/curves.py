"""Training curves of runs from their metrics.jsonl records: the charts, their series, their
figures and their data as CSV. The dashboard's Training page and ``grd-viz report`` draw these.

TensorBoard's habits, with what a static series needs: one chart per scalar or group, smoothing
(an exponential moving average, debiased at the start) only of the dense per-interval ``train``
series, never of evaluations or episodes (20 points of an evaluation series are what the run
measured); a log axis only where the positive values span a decade or more, the points it cannot
draw (zero or below, such as L_sp while its gate is closed) counted in the title, and ticks
written in full; steps/s from the intervals that updated (the warm-up's random steps run at
thousands a second and say nothing of training speed).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import plotly.graph_objects as go

from grd_viz.view.style import PALETTE


@dataclass(frozen=True)
class Chart:
    title: str
    keys: tuple[str, ...]  # "kind:name" of the records drawn
    log: bool = False      # a log axis where the values span decades


CHARTS = (
    Chart("Return: episodes collected (delayed) and evaluations", ("episode:return", "eval:eval_return")),
    Chart("corr(r~, r) at each evaluation", ("eval:reward_corr",)),
    Chart("MSE of r~ at each evaluation", ("eval:reward_mse",), True),
    Chart("Eval return spread (std over episodes)", ("eval:eval_return_std",)),
    Chart("L_rew", ("train:loss/rew",), True),
    Chart("L_dyn", ("train:loss/dyn",)),
    Chart("L_sp and its groups", ("train:loss/sp", "train:loss/sp_s2r", "train:loss/sp_a2r",
                                  "train:loss/sp_s2s_offdiag", "train:loss/sp_s2s_diag", "train:loss/sp_a2s"), True),
    Chart("Kept edges per mask", ("train:kept/s2r", "train:kept/a2r", "train:kept/s2s", "train:kept/a2s")),
    Chart("SAC critic loss", ("train:loss/critic",), True),
    Chart("SAC actor loss", ("train:loss/actor",)),
    Chart("SAC temperature alpha", ("train:sac/alpha",), True),
    Chart("SAC policy entropy", ("train:sac/entropy",)),
    Chart("SAC Q", ("train:sac/q",)),
    Chart("Mean r~ of the SAC batch", ("train:reward/pred_mean",)),
    Chart("Steps per second (intervals that updated)", ("train:sps",)),
)
def _wrapped(text: str, width: int = 34) -> str:
    """A title broken into lines of about ``width`` characters (plotly does not wrap, and two charts
    a row on a narrow page cut a long one)."""
    import textwrap

    return "<br>".join(textwrap.wrap(text, width)) or text


LOG_SPAN = 10.0  # a log axis when the positive values' max / min is at least this


def log_ticks(lo: float, hi: float) -> dict[str, Any]:
    """Tick values and their text for a log axis over [lo, hi]: every decade, written as a power
    of ten, over two decades or more (every second or third one over many, so at most about six
    labels); else 1, 2 and 5 times each decade, written in full (never the bare leading digits
    plotly writes for the ticks between decades)."""
    a, b = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
    if b - a >= 3:
        step = max(1, math.ceil((b - a) / 6))
        ks = range(b - step * ((b - a) // step), b + 1, step)  # from the top decade down
        return {"tickvals": [10.0 ** k for k in ks], "ticktext": [f"10<sup>{k}</sup>" for k in ks]}
    vals = [m * 10.0 ** k for k in range(a, b + 1) for m in (1, 2, 5) if lo / 1.5 <= m * 10.0 ** k <= hi * 1.5]
    return {"tickvals": vals, "ticktext": [f"{v:.4g}" for v in vals]}


def smooth(y: list, weight: float) -> list:
    """TensorBoard's smoothing: an exponential moving average, debiased at the start; None stays."""
    out, last, n = [], 0.0, 0
    for v in y:
        if v is None or not np.isfinite(v):
            out.append(None)
            continue
        n += 1
        last = weight * last + (1 - weight) * v
        out.append(last / (1 - weight ** n))
    return out


@dataclass
class Series:
    """One key of one run: steps, wall-clock seconds since the run's first record (None where
    the file has no times), values."""

    run: str
    key: str
    step: list[int]
    wall: list[float | None]
    value: list[float]

    @property
    def kind(self) -> str:
        return self.key.split(":")[0]

    @property
    def name(self) -> str:
        return self.key.split(":")[1]


def _updating(records: list[dict]) -> set[int]:
    """The indices of train records whose interval updated, after the first such one (the interval
    in which the warm-up ended is part random steps)."""
    out, prev, began = set(), None, False
    for i, r in enumerate(records):
        if r["kind"] != "train" or not isinstance(r.get("updates"), (int, float)):
            continue
        if prev is not None and r["updates"] > prev:
            if began:
                out.add(i)
            began = True
        prev = r["updates"]
    return out


def series(run: str, records: list[dict], key: str) -> Series:
    """The values of ``key`` ("kind:name") in a run's records, in order."""
    kind, name = key.split(":")
    t0 = next((r["time"] for r in records if isinstance(r.get("time"), (int, float))), None)
    keep = _updating(records) if key == "train:sps" else None
    rows = [r for i, r in enumerate(records) if r["kind"] == kind and r.get(name) is not None
            and (keep is None or i in keep)]
    wall = [float(r["time"] - t0) if t0 is not None and isinstance(r.get("time"), (int, float)) else None for r in rows]
    return Series(run, key, [r["step"] for r in rows], wall, [float(r[name]) for r in rows])


def chart_series(chart: Chart, runs: dict[str, list[dict]]) -> list[Series]:
    """Every non-empty series of a chart over the runs (run name -> its records)."""
    out = [series(run, recs, key) for run, recs in runs.items() for key in chart.keys]
    return [s for s in out if s.step]


def has_wall_time(runs: dict[str, list[dict]]) -> bool:
    return any(isinstance(r.get("time"), (int, float)) for recs in runs.values() for r in recs)


def chart_figure(chart: Chart, drawn: list[Series], smoothing: float = 0.6, log_ok: bool = True,
                 x: str = "step", several_runs: bool = False) -> go.Figure | None:
    """The chart's figure (None when no series has a point). ``x``: "step" or "wall" (hours
    since each run's first record)."""
    if not drawn:
        return None
    positive = [v for s in drawn for v in s.value if v > 0 and math.isfinite(v)]
    log = chart.log and log_ok and bool(positive) and max(positive) / min(positive) >= LOG_SPAN
    hidden = sum(1 for s in drawn for v in s.value if v <= 0) if log else 0
    fig = go.Figure()
    for i, s in enumerate(drawn):
        color = PALETTE[i % len(PALETTE)]
        xs = s.step if x == "step" else [None if w is None else w / 3600 for w in s.wall]
        ys = [v if (v > 0 or not log) else None for v in s.value]
        label = f"{s.run} · {s.name}" if several_runs else s.name
        if s.kind == "episode":  # raw points, as collected
            fig.add_trace(go.Scatter(x=xs, y=ys, mode="markers", name=label,
                                     marker={"size": 3, "opacity": 0.35, "color": color}))
            continue
        if s.kind == "train" and smoothing > 0 and len(ys) > 2:  # the raw series faint, the smoothed on top
            fig.add_trace(go.Scatter(x=xs, y=ys, mode="lines", line={"color": color, "width": 1}, opacity=0.3,
                                     showlegend=False, hoverinfo="skip"))
            ys = smooth(ys, smoothing)
        mode = "lines+markers" if s.kind == "eval" else "lines"
        fig.add_trace(go.Scatter(x=xs, y=ys, mode=mode, name=label, line={"color": color}, marker={"size": 5}))
    head = _wrapped(chart.title)
    # the subtitle wrapped too, a line of its own each: a chart two a row on a narrow page cuts a long line
    sub = "".join(f"<br><sup>{line}</sup>" for line in
                  _wrapped(f"{hidden} point(s) at or below zero are not drawn on the log axis", 44).split("<br>")) \
        if hidden else ""
    title = head + sub
    yaxis: dict[str, Any] = {"type": "log", **log_ticks(min(positive), max(positive))} if log else {"type": "linear"}
    entries = len(fig.data) - sum(1 for t in fig.data if t.showlegend is False)
    legend_room = 22 * entries if entries > 1 else 0  # a narrow chart lists its legend one entry a line
    fig.update_layout(title={"text": title, "font": {"size": 14}},
                      height=320 + 14 * sub.count("<br>") + legend_room, template="plotly_white",
                      margin={"t": 44 + 18 * head.count("<br>") + 16 * sub.count("<br>"), "b": 40 + legend_room,
                              "l": 50, "r": 10},
                      yaxis=yaxis,
                      xaxis_title="environment step" if x == "step" else "wall-clock hours since the run began",
                      legend={"orientation": "h", "y": -56 / (180 + legend_room), "x": 0, "yanchor": "top",
                              "font": {"size": 11}})
    return fig


def chart_csv(drawn: list[Series]) -> str:
    """The chart's data, one row per point: run, series, step, wall-clock seconds, value."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["run", "series", "step", "wall_seconds", "value"])
    for s in drawn:
        for st, wl, v in zip(s.step, s.wall, s.value):
            w.writerow([s.run, s.key, st, "" if wl is None else f"{wl:.3f}", repr(v)])
    return buf.getvalue()
