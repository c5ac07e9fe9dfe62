"""The pictures in docs/images/: every dashboard page, every figure and the Rerun replay of a
shipped model, as a new user sees them (headless Debian chromium through Playwright; kaleido for
the figures; Rerun's web viewer for the replay).

    python docs/screenshots.py [--checkpoint models/HalfCheetah-grd-s0/checkpoint.pt] [--out docs/images]

Each PNG is reduced to a palette when it is over 300 KB. It prints every file with its size.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parent.parent
PAGES = ["runs", "graph", "masks", "rewards", "compare", "training"]
LIMIT = 300_000


def shrink(path: Path) -> None:
    """A palette PNG (256 colours) when the file is over LIMIT: plots and screenshots stay sharp."""
    from PIL import Image

    if path.stat().st_size <= LIMIT:
        return
    img = Image.open(path).convert("RGB")
    for colors in (256, 128, 64):
        img.quantize(colors=colors, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)
        if path.stat().st_size <= LIMIT:
            return
    w, h = img.size
    img.resize((w * 3 // 4, h * 3 // 4)).quantize(colors=128).save(path, optimize=True)


def figures(ckpt_path: Path, out: Path) -> list[Path]:
    from grd_viz.store.checkpoint import load_checkpoint
    from grd_viz.view.figures import dag_figure, figure_a1, mask_heatmaps, summary_figure, write_static
    from grd_viz.view.graph import MaskSet, reward_graph, reward_summary
    from grd_viz.view.rollout import episode

    ckpt = load_checkpoint(ckpt_path)
    title = f"{ckpt.env.id} · {ckpt.method} · step {ckpt.step}"
    ms = MaskSet.from_checkpoint(ckpt)
    made = []
    for name, fig in (("graph-halfcheetah.png", dag_figure(reward_graph(ms, 2), title)),
                      ("summary-halfcheetah.png", summary_figure(reward_summary(ms), title)),
                      ("masks-halfcheetah.png", mask_heatmaps(ms, title)),
                      ("figure-a1-halfcheetah.png", figure_a1(episode(ckpt, 0), title))):
        write_static(fig, out / name, scale=1.0)
        made.append(out / name)
    return made


def pages(folder: Path, out: Path) -> list[Path]:
    from playwright.sync_api import sync_playwright

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen([sys.executable, "-m", "grd_viz.cli", "dashboard", str(folder), "--port", str(port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    made = []
    try:
        for _ in range(120):
            try:
                if urllib.request.urlopen(f"http://127.0.0.1:{port}/_stcore/health", timeout=1).read() == b"ok":
                    break
            except OSError:
                time.sleep(0.5)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox", "--disable-gpu"])
            page = browser.new_page(viewport={"width": 1500, "height": 1700})
            for name in PAGES:
                page.goto(f"http://127.0.0.1:{port}/{'' if name == 'runs' else name}")
                page.wait_for_timeout(4000)
                for _ in range(60):  # until Streamlit has finished running the page
                    if not page.locator('[data-testid="stStatusWidget"]').count():
                        break
                    page.wait_for_timeout(500)
                page.wait_for_timeout(1500)
                path = out / f"dashboard-{name}.png"
                page.screenshot(path=str(path), full_page=True)
                made.append(path)
            browser.close()
    finally:
        server.terminate()
        server.wait(10)
    return made


def replay_view(out: Path, ckpt: Path) -> list[Path]:
    """``grd-viz replay`` of 150 steps, opened in Rerun's web viewer (software WebGL)."""
    from playwright.sync_api import sync_playwright

    from grd_viz.view.rerun_io import _rerun_binary

    rrd = out / "replay.rrd.tmp"
    subprocess.run([sys.executable, "-m", "grd_viz.cli", "replay", str(ckpt), "--max-steps", "150", "--save",
                    str(rrd.with_suffix(".rrd")), "--no-progress"], check=True, capture_output=True)
    rrd = rrd.with_suffix(".rrd")
    ports = []
    for _ in range(2):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    viewer = subprocess.Popen([_rerun_binary(), str(rrd), "--web-viewer", "--web-viewer-port", str(ports[0]), "--port",
                               str(ports[1]), "--bind", "127.0.0.1"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    path = out / "replay-rerun.png"
    try:
        time.sleep(5)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=[
                "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                "--ignore-gpu-blocklist"])
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(f"http://127.0.0.1:{ports[0]}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{ports[1]}%2Fproxy")
            page.wait_for_timeout(25000)
            page.screenshot(path=str(path))
            browser.close()
    finally:
        viewer.terminate()
        rrd.unlink(missing_ok=True)
    return [path]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=str(ROOT / "models" / "HalfCheetah-grd-s0" / "checkpoint.pt"))
    ap.add_argument("--folder", default=str(ROOT / "models"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "images"))
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for path in figures(Path(a.checkpoint), out) + pages(Path(a.folder), out) + replay_view(out, Path(a.checkpoint)):
        shrink(path)
        print(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: {path.stat().st_size / 1000:.0f} KB")


if __name__ == "__main__":
    main()
