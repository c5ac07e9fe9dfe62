"""Drawing a large causal graph: Humanoid-size masks (348 state dims, 17 actions) through the
library, timed step by step, with and without the threshold and hiding that keep it legible.

    python bench/graph.py [--obs 348] [--act 17] [--density 0.02]

P(edge) is drawn at random with about ``density`` of the s->s / a->s edges above 0.5 (a learned
sparse graph; the reward masks keep about 40 state and every action dim). Prints, per setting,
the nodes and edges drawn and the seconds to build the networkx graph, the plotly figure and the
standalone HTML page (target: a few seconds).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from grd_viz.view.figures.dag import dag_figure
from grd_viz.view.graph import MaskSet, unrolled_graph


def masks(obs: int, act: int, density: float, seed: int = 0) -> MaskSet:
    rng = np.random.default_rng(seed)

    def probs(shape, p_on):
        on = rng.random(shape) < p_on
        return np.where(on, rng.uniform(0.5, 1.0, shape), rng.uniform(0.0, 0.5, shape) ** 3)

    p = {"s2r": probs(obs, 40 / obs), "a2r": probs(act, 1.0), "s2s": probs((obs, obs), density),
         "a2s": probs((act, obs), density)}
    return MaskSet.from_arrays(p)


def browser_seconds(page: Path) -> float:
    """Seconds until headless chromium (Playwright, Debian's /usr/bin/chromium) has drawn the plot."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
        pg = b.new_page()
        t = time.perf_counter()
        pg.goto(page.as_uri())
        pg.wait_for_selector(".js-plotly-plot .main-svg", timeout=120_000)
        pg.wait_for_function("document.querySelector('.js-plotly-plot')._fullLayout !== undefined")
        dt = time.perf_counter() - t
        b.close()
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--obs", type=int, default=348)
    ap.add_argument("--act", type=int, default=17)
    ap.add_argument("--density", type=float, default=0.02)
    ap.add_argument("--no-browser", action="store_true", help="skip timing the page in headless chromium")
    a = ap.parse_args()
    ms = masks(a.obs, a.act, a.density)
    settings = [("greedy mask, K=2", dict(slices=2)),
                ("greedy mask, K=2, hide unused", dict(slices=2, hide_unused=True)),
                ("reward masks only, K=3, hide unused", dict(slices=3, hide_unused=True, masks=("s2r", "a2r"))),
                ("P >= 0.9, K=2, hide unused", dict(slices=2, threshold=0.9, hide_unused=True))]
    print(f"{a.obs} state dims, {a.act} actions, s->s density {a.density}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, kw in settings:
            t0 = time.perf_counter()
            g = unrolled_graph(ms, **kw)
            t1 = time.perf_counter()
            fig = dag_figure(g, title=name)
            t2 = time.perf_counter()
            out = Path(tmp) / "g.html"
            fig.write_html(out, include_plotlyjs=True)
            t3 = time.perf_counter()
            shown = "" if a.no_browser else f"  browser {browser_seconds(out):5.2f} s"
            print(f"{name:40s} {g.number_of_nodes():6d} nodes {g.number_of_edges():6d} edges | graph {t1 - t0:5.2f} s  "
                  f"figure {t2 - t1:5.2f} s  html {t3 - t2:5.2f} s ({out.stat().st_size / 1e6:.1f} MB)  total "
                  f"{t3 - t0:5.2f} s{shown}")


if __name__ == "__main__":
    main()
