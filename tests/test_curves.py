"""The training curves' rules: evaluations drawn as measured, log axes that read, zeros counted,
steps/s from the intervals that trained, CSV of what is drawn."""

import csv
import io

from grd_viz.view.curves import (
    CHARTS,
    chart_csv,
    chart_figure,
    chart_series,
    log_ticks,
    series,
)


def _records():
    recs = []
    for step in range(1000, 21000, 1000):  # warm-up to 10k: no updates, 10k steps/s
        warm = step <= 10000
        recs.append({"kind": "train", "step": step, "time": 100.0 + step / (10000 if warm else 20),
                     "updates": 0 if warm else step - 10000, "sps": 10000.0 if warm else 20.0,
                     "loss/rew": 1.0 / step, "loss/sp": 0.0 if step < 15000 else 1e-4 * step / 1000,
                     "loss/sp_s2r": 0.0 if step < 15000 else 3e-5})
    for i, step in enumerate(range(10000, 21000, 10000)):
        recs.append({"kind": "eval", "step": step, "time": 500.0 + i, "eval_return": [100.0, 5445.0][i]})
    return sorted(recs, key=lambda r: r["step"])


def chart(title):
    return next(c for c in CHARTS if c.title.startswith(title))


def test_evaluations_are_drawn_as_logged_whatever_the_smoothing():
    c = chart("Return")
    fig = chart_figure(c, chart_series(c, {"run": _records()}), smoothing=0.9)
    ev = [t for t in fig.data if t.name == "eval_return"]
    assert len(ev) == 1 and list(ev[0].y) == [100.0, 5445.0]  # the run logged 5445 at the last one


def test_train_series_are_smoothed_over_their_raw_values():
    c = chart("L_rew")
    fig = chart_figure(c, chart_series(c, {"run": _records()}), smoothing=0.6)
    assert len(fig.data) == 2 and fig.data[0].showlegend is False and list(fig.data[1].y) != list(fig.data[0].y)


def test_log_axes_have_readable_ticks():
    for lo, hi in ((0.013, 0.4), (2e-5, 3.0), (1.0, 12.0)):
        t = log_ticks(lo, hi)
        assert t["tickvals"] == sorted(t["tickvals"]) and len(t["tickvals"]) == len(set(t["tickvals"])) >= 2
        for v, text in zip(t["tickvals"], t["ticktext"]):  # every label is the value itself, not a bare digit
            assert text == f"{v:.4g}" or text.startswith("10<sup>")


def test_zeros_keep_the_log_axis_and_are_counted():
    """L_sp is 0 while its gate is closed: the axis stays log, the zeros are not drawn, the title says how many."""
    c = chart("L_sp")
    fig = chart_figure(c, chart_series(c, {"run": _records()}), smoothing=0.0)
    assert fig.layout.yaxis.type == "log"
    assert "28 point(s) at or below zero" in fig.layout.title.text  # 14 zeros in each of the two series
    assert all(v is None or v > 0 for t in fig.data for v in t.y)


def test_steps_per_second_leaves_out_the_warm_up():
    s = series("run", _records(), "train:sps")
    assert s.value and set(s.value) == {20.0} and s.step[0] == 12000  # 11000 straddles the warm-up's end


def test_wall_time_axis_and_csv():
    c = chart("L_rew")
    found = chart_series(c, {"run": _records()})
    fig = chart_figure(c, found, x="wall")
    assert fig.layout.xaxis.title.text.startswith("wall-clock hours") and max(fig.data[0].x) > 0
    rows = list(csv.DictReader(io.StringIO(chart_csv(found))))
    assert len(rows) == 20 and rows[0]["series"] == "train:loss/rew" and float(rows[0]["value"]) == 1 / 1000
    assert float(rows[0]["wall_seconds"]) == 0.0
