"""A run shared as one file: ``grd-viz report CKPT -o run.html``, self-contained and offline
(plotly.js inlined once). It holds the learned graph (the reward and its ancestors) and its
summary graph, Figure A1 of one whole episode, the masks, the training curves (from the run's
metrics.jsonl), the reward edges with their evidence, and the config. The dashboard offers the
same file."""

from __future__ import annotations

import html
import math
from dataclasses import fields

from grd_viz.view import catalog
from grd_viz.view.curves import CHARTS, chart_figure, chart_series
from grd_viz.view.style import EVIDENCE_TEXT_COLORS

#: the training charts a report draws (by their titles' start)
REPORT_CHARTS = ("Return", "corr(r~, r)", "L_rew", "L_dyn", "L_sp", "Kept edges")
STYLE = """
body { font-family: Helvetica, Arial, sans-serif; margin: 24px auto; max-width: 1180px; color: #222; }
h1 { font-size: 24px; margin-bottom: 4px; } h2 { font-size: 19px; margin-top: 36px; border-bottom: 1px solid #ddd; }
p.sub { color: #555; margin-top: 0; } table { border-collapse: collapse; font-size: 13px; }
td, th { border-bottom: 1px solid #eee; padding: 4px 10px; text-align: left; } th { background: #fafafa; }
td.num { text-align: right; font-variant-numeric: tabular-nums; } .figure { margin: 10px 0 18px; }
.note { color: #666; font-size: 13px; } .confirmed { font-weight: bold; } .in-a-confirmed-group { font-style: italic; }
""" + "".join(f".{state.replace(' ', '-')} {{ color: {color}; }} " for state, color in EVIDENCE_TEXT_COLORS.items())


def _figure(fig, div_id: str) -> str:
    return '<div class="figure">' + fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id,
                                                config={"displaylogo": False}) + "</div>"


def _num(x, fmt: str = ".3g") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def build_report(ckpt, seed: int = 0, max_steps: int = 0, episode=None) -> str:
    """The report of a loaded checkpoint as one HTML page (``episode``: its Figure A1 data, else
    one deterministic episode is rolled out here)."""
    import plotly.offline

    from grd_viz.view.figures.dag import dag_figure
    from grd_viz.view.figures.masks import mask_heatmaps
    from grd_viz.view.figures.rewards import figure_a1
    from grd_viz.view.figures.summary import summary_figure
    from grd_viz.view.graph import MaskSet, reward_graph, reward_summary

    title = f"{ckpt.env.id} · {ckpt.method} · step {ckpt.step}"
    parts = [f"<h1>{html.escape(title)}</h1>",
             f'<p class="sub">{html.escape(str(ckpt.path))} · seed {ckpt.config.seed} · written '
             f'{html.escape(ckpt.created or "-")} · grd-viz {html.escape(ckpt.versions.get("grd_viz", "?"))}</p>']
    corr = float(ckpt.history.reward_corr[-1]) if len(ckpt.history) else math.nan
    parts.append(f"<p>Eval return at the last evaluation {_num(ckpt.last_return, '.1f')} (best "
                 f"{_num(ckpt.best_return, '.1f')}); corr(r~, r) {_num(corr)}; {ckpt.counters.episodes} episodes, "
                 f"{ckpt.counters.updates} updates.</p>")
    if ckpt.masks is not None:
        ms = MaskSet.from_checkpoint(ckpt)
        parts += ["<h2>The learned causal graph: the reward and its ancestors</h2>",
                  _figure(dag_figure(reward_graph(ms, 2), title=title), "graph"),
                  "<h2>The summary graph</h2>", _figure(summary_figure(reward_summary(ms), title=title), "summary"),
                  "<h2>The reward edges and their evidence</h2>", _evidence_table(ckpt)]
    if episode is None:
        from grd_viz.view.rollout import episode as roll

        episode = roll(ckpt, seed, max_steps)
    parts += ["<h2>Figure A1: the redistributed and the grounded reward of one episode</h2>",
              _figure(figure_a1(episode, title=title, interactive=False), "figure_a1")]
    if ckpt.masks is not None:
        parts += ["<h2>The masks: P(edge), a training quantity; ● the greedy mask keeps the edge</h2>",
                  _figure(mask_heatmaps(MaskSet.from_checkpoint(ckpt), title=title), "masks")]
    parts += ["<h2>Training curves</h2>", _curves(ckpt)]
    parts += ["<h2>The config</h2>", _config_table(ckpt)]
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>" + html.escape(title) + "</title><style>" + STYLE
            + "</style><script type='text/javascript'>" + plotly.offline.get_plotlyjs() + "</script></head><body>"
            + "\n".join(parts) + "</body></html>")


def _evidence_table(ckpt) -> str:
    from grd_viz.learn.edges import evidence_note, states_legend

    head = "<tr><th>edge</th><th>evidence</th><th>effect</th><th>95% interval</th><th>p</th><th>group</th>" \
           "<th>learned mask</th><th>P(edge)</th></tr>"
    rows = []
    for e in ckpt.reward_edges():
        x = e.evidence
        cells = ("<td>-</td><td></td><td></td><td></td><td></td>" if x is None else
                 f"<td class='{css_class(x.state)}'>{x.state}</td><td class='num'>{x.effect:.2e}</td>"
                 f"<td class='num'>[{x.low:.2e}, {x.high:.2e}]</td><td class='num'>{x.p:.2g}</td>"
                 f"<td>{html.escape(f'{x.group} ({x.group_state})' if x.group else '')}</td>")
        rows.append(f"<tr><td>{html.escape(e.label)} → r</td>{cells}<td>{'kept' if e.kept else 'dropped'}</td>"
                    f"<td class='num'>{e.p_edge:.2f}</td></tr>")
    ev = ckpt.evidence
    if ev is None:
        note = ("No evidence is stored in this checkpoint (grd-viz evidence RUN --save takes it on the run's buffer). "
                "P(edge) is a training quantity, not a confidence.")
    else:
        note = evidence_note(ev) + " " + states_legend(markdown=False) + " " + " ".join(ev.group_lines())
    return f"<p class='note'>{html.escape(note)}</p><table>{head}{''.join(rows)}</table>"


def css_class(state: str) -> str:
    """An evidence state as a CSS class name (STYLE's)."""
    return state.replace(" ", "-")


def _curves(ckpt) -> str:
    records = catalog.metrics_file(ckpt.path.parent).records
    if not records:
        return "<p class='note'>No metrics.jsonl beside this checkpoint.</p>"
    out = []
    for i, chart in enumerate(c for c in CHARTS if c.title.startswith(REPORT_CHARTS)):
        fig = chart_figure(chart, chart_series(chart, {"run": records}), smoothing=0.6)
        if fig is not None:
            fig.update_layout(width=560, height=320)
            out.append(f'<div style="display:inline-block">{_figure(fig, f"curve{i}")}</div>')
    return "".join(out)


def _config_table(ckpt) -> str:
    rows = "".join(f"<tr><td>{f.name}</td><td>{html.escape(repr(getattr(ckpt.config, f.name)))}</td></tr>"
                   for f in fields(ckpt.config))
    return "<table><tr><th>field</th><th>value</th></tr>" + rows + "</table>"
