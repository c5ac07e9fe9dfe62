"""The pictures in docs/images/: every dashboard page, every figure and the Rerun replay of a
shipped model, as a new user sees them (headless Debian chromium through Playwright; kaleido for
the figures; Rerun's web viewer for the replay).

    python docs/screenshots.py [--checkpoint models/HalfCheetah-grd-s0/checkpoint.pt] [--out docs/images]
                               [--only figures pages replay sweep report video] [--pages dynamics whatif]
                               [--sweep FOLDER]

Each dashboard page is taken at 1400 and 900 px wide. The Sweep page's picture is of the shipped
sweep ``models/sweep-demo`` (SWEEP_DEMO below makes it again). The report is ``grd-viz report``'s
HTML file opened in chromium; the video frame is one frame of ``grd-viz replay --video``.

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
PAGES = ["runs", "graph", "masks", "rewards", "dynamics", "whatif", "compare", "training"]  # on the shipped models
SWEEP_DEMO = ("grd-viz sweep --envs grd_viz/CausalChain-v0 --methods grd --grid sparsity_reduce=sum,mean --seeds 0 1 2 "
              "--set steps=4000 --set warmup_steps=1000 --set causal_lr=5e-3 --set eval_every=500 "
              "--set checkpoint_every=1000 --set eval_episodes=2 --set hidden=64 --set save_buffer=false "
              "--out models/sweep-demo")  # the shipped sweep of the Sweep page's picture
TALL = {"dynamics": 3500, "whatif": 2300, "sweep": 2300, "training": 2600}
WHATIF_EDGE = "s2r: rootx velocity"  # the edit the What if picture shows: the forward velocity's edge cut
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
    """The graph, the summary graph, the masks and Figure A1 of a checkpoint, named by its task
    (``graph-halfcheetah.png``, ``figure-a1-ant.png``, ...)."""
    from grd_viz.config import task_name
    from grd_viz.learn.runstate import load_checkpoint
    from grd_viz.view.figures.dag import dag_figure
    from grd_viz.view.figures.masks import mask_heatmaps
    from grd_viz.view.figures.rewards import figure_a1
    from grd_viz.view.figures.static import write_static
    from grd_viz.view.figures.summary import summary_figure
    from grd_viz.view.graph import MaskSet, reward_graph, reward_summary
    from grd_viz.view.rollout import episode

    ckpt = load_checkpoint(ckpt_path)
    title = f"{ckpt.env.id} · {ckpt.method} · step {ckpt.step}"
    task = task_name(ckpt.env.id).lower()
    ms = MaskSet.from_checkpoint(ckpt)
    made = []
    for name, fig in ((f"graph-{task}.png", dag_figure(reward_graph(ms, 2), title)),
                      (f"summary-{task}.png", summary_figure(reward_summary(ms), title)),
                      (f"masks-{task}.png", mask_heatmaps(ms, title)),
                      (f"figure-a1-{task}.png", figure_a1(episode(ckpt, 0), title, interactive=False))):
        # Figure A1 as `grd-viz figure -o x.png` writes it: the whole episode, the paper's shape
        size = {"width": 1000, "height": 450} if name.startswith("figure-a1") else {}
        size["scale"] = 1.0
        write_static(fig, out / name, **size)
        made.append(out / name)
    return made


def settle(page) -> None:
    """Wait until Streamlit has finished running the page: nothing running, no placeholder left,
    and the page's elements unchanged for three seconds."""
    page.wait_for_timeout(3000)
    probe = """() => [document.querySelectorAll('*').length, document.body.innerText.length,
                      document.querySelectorAll('[data-testid="stSkeleton"], .stSpinner, [data-stale="true"]').length,
                      document.querySelectorAll('[data-testid="stDataFrame"]').length
                      - document.querySelectorAll('[data-testid="data-grid-canvas"]').length].join(',')"""
    last, quiet = None, 0
    for _ in range(180):
        now = page.evaluate(probe)
        busy = page.locator('[data-testid="stStatusWidget"]').count() or now.split(",")[2:] != ["0", "0"]
        quiet = 0 if busy or now != last else quiet + 1
        if quiet >= 3:
            break
        last = now
        page.wait_for_timeout(1000)
    page.wait_for_timeout(1000)


def pages(folder: Path, out: Path, names: list[str] = PAGES, widths: tuple[int, ...] = (1400, 900)) -> list[Path]:
    """Every page at each window width (``dashboard-<page>.png`` at the first, ``-<width>`` after)."""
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
            page = browser.new_page(viewport={"width": widths[0], "height": 1700})
            for width in widths:
                for name in names:  # Streamlit scrolls inside the page: a tall window shows a long one whole
                    page.set_viewport_size({"width": width, "height": TALL.get(name, 1700)})
                    page.goto(f"http://127.0.0.1:{port}/{'' if name == 'runs' else name}")
                    settle(page)
                    if name == "whatif":  # an edit chosen, as a visitor would: type into the cut box
                        box = page.locator('[data-testid="stMultiSelect"]').first
                        box.click()
                        page.keyboard.type(WHATIF_EDGE)
                        page.keyboard.press("Enter")
                        page.keyboard.press("Escape")
                        settle(page)
                    path = out / (f"dashboard-{name}.png" if width == widths[0] else f"dashboard-{name}-{width}.png")
                    page.screenshot(path=str(path), full_page=True)
                    made.append(path)
            browser.close()
    finally:
        server.terminate()
        server.wait(10)
    return made


def replay_views(out: Path, ckpt: Path) -> list[Path]:
    """``grd-viz replay`` of 150 steps in Rerun's web viewer: its first tab, and its dynamics tab."""
    return [replay_view(out / "replay-rerun.png", ckpt, []),
            replay_view(out / "replay-dynamics.png", ckpt, ["--open-tab", "dynamics"])]


def replay_view(path: Path, ckpt: Path, extra: list[str]) -> Path:
    """``grd-viz replay`` of 150 steps, opened in Rerun's web viewer (software WebGL)."""
    out = path.parent
    from playwright.sync_api import sync_playwright

    from grd_viz.view.rerun_io import _rerun_binary

    rrd = out / "replay.rrd.tmp"
    subprocess.run([sys.executable, "-m", "grd_viz.cli", "replay", str(ckpt), "--max-steps", "150", "--save",
                    str(rrd.with_suffix(".rrd")), "--no-progress", *extra], check=True, capture_output=True)
    rrd = rrd.with_suffix(".rrd")
    ports = []
    for _ in range(2):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            ports.append(s.getsockname()[1])
    viewer = subprocess.Popen([_rerun_binary(), str(rrd), "--web-viewer", "--web-viewer-port", str(ports[0]), "--port",
                               str(ports[1]), "--bind", "127.0.0.1"], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        time.sleep(5)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=[
                "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                "--ignore-gpu-blocklist"])
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(f"http://127.0.0.1:{ports[0]}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{ports[1]}%2Fproxy")
            page.wait_for_timeout(40000)  # the software rasteriser streams and draws 150 steps slowly
            page.screenshot(path=str(path))
            browser.close()
    finally:
        viewer.terminate()
        rrd.unlink(missing_ok=True)
    return path


def report_view(out: Path, ckpt: Path) -> list[Path]:
    """``grd-viz report`` of the checkpoint, its top opened in chromium at 1400 px."""
    from playwright.sync_api import sync_playwright

    html = out / "report.html.tmp"
    subprocess.run([sys.executable, "-m", "grd_viz.cli", "report", str(ckpt), "-o", str(html.with_suffix(".html")),
                    "--max-steps", "300"], check=True, capture_output=True)
    html = html.with_suffix(".html")
    path = out / "report.png"
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1400, "height": 1500})
            page.goto(html.resolve().as_uri())
            page.wait_for_timeout(4000)
            page.screenshot(path=str(path))
            browser.close()
    finally:
        html.unlink(missing_ok=True)
    return [path]


def video_frame(out: Path, ckpt: Path) -> list[Path]:
    """Frame 120 of ``grd-viz replay --video``: the MuJoCo frame with r_t and r~_t drawn under it."""
    import imageio.v3 as iio

    mp4 = out / "video.tmp.mp4"
    subprocess.run([sys.executable, "-m", "grd_viz.cli", "replay", str(ckpt), "--max-steps", "150", "--video",
                    str(mp4), "--save", str(out / "video.tmp.rrd"), "--no-progress", "--no-contributions"],
                   check=True, capture_output=True)
    path = out / "video-frame.png"
    try:
        import imageio

        with imageio.get_reader(str(mp4)) as reader:
            frame = reader.get_data(120)
        iio.imwrite(path, frame)
    finally:
        mp4.unlink(missing_ok=True)
        (out / "video.tmp.rrd").unlink(missing_ok=True)
    return [path]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=str(ROOT / "models" / "HalfCheetah-grd-s0" / "checkpoint.pt"))
    ap.add_argument("--folder", default=str(ROOT / "models"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "images"))
    ap.add_argument("--only", nargs="+", choices=["figures", "pages", "replay", "sweep", "report", "video"],
                    help="make only these pictures")
    ap.add_argument("--sweep", default=str(ROOT / "models" / "sweep-demo"),
                    help="the grd-viz sweep folder of the Sweep page's picture (skipped when it is missing)")
    ap.add_argument("--pages", nargs="+", choices=PAGES, default=PAGES, help="the dashboard pages to take")
    ap.add_argument("--widths", nargs="+", type=int, default=[1400, 900], help="window widths of the pages' pictures")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    only = set(a.only or ["figures", "pages", "replay", "report", "video"])
    made = (figures(Path(a.checkpoint), out) if "figures" in only else []) + \
        (pages(Path(a.folder), out, a.pages, tuple(a.widths)) if "pages" in only else []) + \
        (replay_views(out, Path(a.checkpoint)) if "replay" in only else []) + \
        (report_view(out, Path(a.checkpoint)) if "report" in only else []) + \
        (video_frame(out, Path(a.checkpoint)) if "video" in only else []) + \
        (pages(Path(a.sweep), out, ["sweep"]) if ("sweep" in only or not a.only) and Path(a.sweep).is_dir() else [])
    for path in made:
        shrink(path)
        print(f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}: {path.stat().st_size / 1000:.0f} KB")


if __name__ == "__main__":
    main()
