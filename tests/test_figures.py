
import numpy as np
import pytest

from grd_viz.view.figures.dag import dag_figure
from grd_viz.view.figures.masks import diff_figure, evolution_figure, mask_heatmaps
from grd_viz.view.graph import graph_diff, node_positions, unrolled_graph
from grd_viz.view.style import edge_width

from .forked_cli import run_many
from .test_graph import fixed_masks


def _arrows(fig):
    return {a.name: a for a in fig.layout.annotations if a.showarrow}


def test_one_arrow_per_kept_edge_in_the_right_columns():
    g = unrolled_graph(fixed_masks(), slices=2)
    fig = dag_figure(g)
    arrows = _arrows(fig)
    assert set(arrows) == {f"{u}->{v}" for u, v in g.edges}
    pos = node_positions(g)
    for (u, v) in g.edges:
        a = arrows[f"{u}->{v}"]
        assert (a.ax, a.ay) == pos[u] and (a.x, a.y) == pos[v]
        assert round(a.ax) == g.nodes[u]["slice"] and int(a.x) == g.nodes[v]["slice"]
        assert "P(edge)" in a.hovertext and g.nodes[u]["label"] in a.hovertext
    # widths ordered like the probabilities
    by_prob = sorted(g.edges(data=True), key=lambda e: e[2]["prob"])
    widths = [arrows[f"{u}->{v}"].arrowwidth for u, v, _ in by_prob]
    assert widths == sorted(widths) and widths[-1] == edge_width(max(d["prob"] for *_, d in by_prob))
    # within-slice edges look different from lagged ones
    assert arrows["a0@0->r@0"].arrowcolor.split("(")[1][:10] != arrows["s0@0->s1@1"].arrowcolor.split("(")[1][:10]
    # rows: states above actions above the reward; labels on the nodes
    assert pos["s0@0"][1] > pos["s2@0"][1] > pos["a0@0"][1] > pos["r@0"][1]
    texts = [t for tr in fig.data for t in (tr.text or [])]
    assert {"pos", "vel", "noise", "push", "idle", "r_t"} <= set(texts)


def test_threshold_changes_the_number_of_arrows():
    ms = fixed_masks()
    n_greedy = len(_arrows(dag_figure(unrolled_graph(ms, slices=2))))
    n_low = len(_arrows(dag_figure(unrolled_graph(ms, slices=2, threshold=0.05))))
    assert n_low > n_greedy


def test_large_graphs_use_traces_not_annotations():
    rng = np.random.default_rng(0)
    from grd_viz.view.graph import MaskSet
    ds, da = 60, 8
    probs = {"s2r": rng.random(ds), "a2r": rng.random(da), "s2s": rng.random((ds, ds)), "a2s": rng.random((da, ds))}
    g = unrolled_graph(MaskSet.from_arrays(probs), slices=2)
    assert g.number_of_edges() > 1500
    fig = dag_figure(g)
    assert len(fig.layout.annotations) == 0 and any(t.mode == "lines" for t in fig.data)


def test_heatmaps_have_the_right_shapes_and_labels():
    ms = fixed_masks()
    fig = mask_heatmaps(ms)
    hm = {t.name: t for t in fig.data}
    assert np.asarray(hm["s2s"].z).shape == (3, 3) and list(hm["s2s"].y) == ["pos", "vel", "noise"]
    assert list(hm["s2s"].x) == ["next pos", "next vel", "next noise"]
    assert np.asarray(hm["a2s"].z).shape == (2, 3) and list(hm["a2s"].y) == ["push", "idle"]
    assert np.asarray(hm["s2r"].z).shape == (3, 1)
    assert np.asarray(hm["a2r"].text).ravel().tolist() == ["●", ""]


def test_evolution_and_diff_figures(tiny_checkpoint):
    from grd_viz.learn.runstate import load_checkpoint

    ck = load_checkpoint(tiny_checkpoint)
    fig = evolution_figure(ck.history, ck.obs_labels, ck.act_labels, "s2r")
    assert [t.name for t in fig.data] == ck.obs_labels and list(fig.data[0].x) == [200, 400]
    a = fixed_masks()
    assert len(diff_figure(graph_diff(a, a)).data[0].x) == 0


def test_graph_cli_writes_every_format(tmp_path):
    formats = ("html", "graphml", "json", "dot")
    refusals = ((["-o", str(tmp_path / "g.txt")], "unknown output type"),
                (["--threshold", "-0.1", "-o", str(tmp_path / "x.html")], "threshold must be in [0, 1]"),
                (["-k", "0", "-o", str(tmp_path / "x.html")], "K must be in 1..32"),
                (["/nonexistent.pt"], "no such file"))
    runs = run_many([["graph", "-o", tmp_path / f"g.{ext}", "-k", "3"] for ext in formats]
                    + [["graph", *args] for args, _ in refusals], tmp_path / "io")
    for ext, r in zip(formats, runs):
        assert r.returncode == 0, r.stderr
        assert (tmp_path / f"g.{ext}").stat().st_size > 0
    assert "plotly" in (tmp_path / "g.html").read_text()[:100000].lower()
    for (args, words), r in zip(refusals, runs[len(formats):]):
        assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)


def test_static_png_and_svg_through_kaleido_and_chromium(tmp_path, tiny_checkpoint, capsys, chromium):
    from grd_viz.cli import main

    png, svg, fig_png = tmp_path / "g.png", tmp_path / "g.svg", tmp_path / "a1.png"
    assert main(["graph", str(tiny_checkpoint), "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert main(["graph", str(tiny_checkpoint), "-o", str(svg), "--hide-unused"]) == 0
    text = svg.read_text()
    assert text.lstrip().startswith("<svg") and "x1" in text  # node labels are drawn in the SVG
    assert main(["figure", str(tiny_checkpoint), "-o", str(fig_png)]) == 0
    assert fig_png.read_bytes()[:4] == b"\x89PNG"


def test_static_export_without_a_browser_is_a_clear_error(tmp_path, tiny_checkpoint, capsys, monkeypatch):
    from grd_viz.cli import main

    monkeypatch.setenv("BROWSER_PATH", str(tmp_path / "no-chromium"))
    assert main(["graph", str(tiny_checkpoint), "-o", str(tmp_path / "g.png")]) == 2
    err = capsys.readouterr().err
    assert "static export failed" in err and "Traceback" not in err and not (tmp_path / "g.png").exists()


def test_each_mask_heatmap_title_sits_over_the_matrix_of_its_shape():
    """Four masks whose shapes all differ (5 state dims, 3 actions): each subplot title names the
    matrix drawn under it."""
    import numpy as np

    from grd_viz.view.figures.masks import mask_heatmaps
    from grd_viz.view.graph import MaskSet

    shapes = {"s2r": (5,), "a2r": (3,), "s2s": (5, 5), "a2s": (3, 5)}
    rng = np.random.default_rng(0)
    probs = {k: rng.uniform(size=v) for k, v in shapes.items()}
    ms = MaskSet(probs=probs, greedy={k: (v > 0.5).astype(float) for k, v in probs.items()},
                 obs_labels=[f"x{i}" for i in range(5)], act_labels=[f"u{i}" for i in range(3)])
    fig = mask_heatmaps(ms)
    want = {"state → reward": (5, 1), "action → reward": (3, 1), "state → next state": (5, 5),
            "action → next state": (3, 5)}
    for a in fig.layout.annotations:  # a title may break its line where its column is narrow
        a.text = a.text.replace("<br>", " ")
    titles = [a for a in fig.layout.annotations if a.text in want]
    assert len(titles) == 4
    for tr in fig.data:
        xd = fig.layout[tr.xaxis.replace("x", "xaxis")].domain
        yd = fig.layout[tr.yaxis.replace("y", "yaxis")].domain
        over = [a.text for a in titles if abs(a.x - (xd[0] + xd[1]) / 2) < 1e-6 and abs(a.y - yd[1]) < 1e-6]
        assert len(over) == 1 and np.asarray(tr.z).shape == want[over[0]], (tr.name, over, np.asarray(tr.z).shape)


def test_figure_a1_says_each_compared_models_corr_and_mse_and_opens_on_a_readable_window(tiny_checkpoint, tmp_path):
    import json

    from grd_viz.cli import main
    from grd_viz.view.figures.rewards import FIGURE_A1_WINDOW, compared_stats, figure_a1
    from grd_viz.view.rollout import EpisodeData, summarize

    t = np.arange(1000)
    g = np.sin(t / 5.0)
    data = EpisodeData(0, None, None, None, g, g + 0.1, summarize(0, 0, g, g + 0.1))
    fig = figure_a1(data, others={"rrd (seed 1)": list(-g)})
    names = [tr.name for tr in fig.data]
    assert names[2] == "redistributed: rrd (seed 1) (corr -1.000, mse 2)"  # mean (2g)^2 = 2 over whole periods
    assert compared_stats(data, {"x": list(-g)})["x"]["corr"] == pytest.approx(-1.0)
    assert list(fig.layout.xaxis.range) == [0, FIGURE_A1_WINDOW] and fig.layout.xaxis.rangeslider.visible
    out = tmp_path / "a1.json"
    assert main(["figure", str(tiny_checkpoint), "-o", str(out), "--compare", str(tiny_checkpoint)]) == 0
    summary = json.loads(out.read_text())["compare_summary"]
    assert list(summary) == ["grd (seed 0)"] and set(summary["grd (seed 0)"]) == {"corr", "mse", "sum"}


def test_the_summary_graph_is_drawn_with_arcs_by_strength_and_lag():
    from grd_viz.view.figures.summary import summary_figure
    from grd_viz.view.graph import reward_summary, summary_graph

    g = summary_graph(fixed_masks())  # s1 -> r, a0 -> r (lag 0); s0 -> s1, a1 -> s2 (lag 1); s1 -> s1 (a loop)
    fig = summary_figure(g, "t")
    arcs = [tr for tr in fig.data if tr.mode == "lines"]
    assert len(arcs) == g.number_of_edges() - 1  # the self-loop is the node's fill, not an arc
    lags = sorted(a.text for a in fig.layout.annotations if a.text in ("0", "1"))
    assert lags == ["0", "0", "1", "1"]
    nodes = next(tr for tr in fig.data if tr.mode == "markers" and tr.hovertext)
    fill = dict(zip([h.split("<br>")[0] for h in nodes.hovertext], nodes.marker.color))
    labels = {a.text for a in fig.layout.annotations}
    assert {"pos", "vel", "<b>r_t</b>"} <= labels  # the labels as annotations, drawn over the arcs
    assert fill["vel"] == pytest.approx(0.95) and fill["pos"] == 0.0  # vel's persistence P(vel -> vel')
    r = reward_summary(fixed_masks(), max_edges=3)
    assert {v for _, v in r.edges} <= {"r", "s1"} and r.number_of_edges() == 3  # into r, then into r's parents


def test_a_report_is_one_offline_file_with_every_figure(tmp_path, tiny_checkpoint):
    """grd-viz report: plotly.js inlined once and no CDN, the graph, summary graph, Figure A1, masks
    and curves as figures whose data reads back from the page, the reward-edge and config tables."""
    import json
    import re

    import numpy as np

    from grd_viz.cli import main

    out = tmp_path / "run.html"
    assert main(["report", str(tiny_checkpoint), "-o", str(out)]) == 0
    page = out.read_text()
    assert page.count("Plotly.newPlot(") >= 6 and not re.search(r"<script[^>]+src=", page)  # nothing fetched
    assert page.count("<script type='text/javascript'>") == 1
    ids = re.findall(r'Plotly\.newPlot\(\s*"([\w-]+)"', page)
    assert {"graph", "summary", "figure_a1", "masks"} <= set(ids)
    a1 = re.search(r'Plotly\.newPlot\(\s*"figure_a1",\s*(\[.*?\])\s*,\s*\{', page, re.S)
    traces = json.loads(a1.group(1))
    def values(v):  # plotly writes arrays as base64 ("bdata") with their dtype
        import base64

        import numpy as np
        return np.frombuffer(base64.b64decode(v["bdata"]), dtype=v["dtype"]) if isinstance(v, dict) else np.array(v)

    assert [t["name"].split(" ")[0] for t in traces] == ["grounded", "redistributed"]
    assert len(values(traces[0]["y"])) == 50 and np.isfinite(values(traces[1]["y"])).all()
    assert "The reward edges and their evidence" in page and "x0 → r" in page and "<td>causal_lr</td>" in page
    assert main(["report", str(tiny_checkpoint), "-o", str(tmp_path / "run.txt")]) == 2
