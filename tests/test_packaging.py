"""What a user installs: the wheel holds the library, the dashboard app and the shipped models,
laid out as grd_viz.store.shipped looks for them."""

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_the_wheel_holds_every_module_the_app_and_the_shipped_models(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation",
                        "-q", "-w", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    names = set(zipfile.ZipFile(next(tmp_path.glob("grd_viz-*.whl"))).namelist())
    modules = {str(p.relative_to(ROOT)) for p in (ROOT / "grd_viz").rglob("*.py")}
    assert modules <= names, sorted(modules - names)
    app = {"grd_viz/" + str(p.relative_to(ROOT)) for p in (ROOT / "app").rglob("*.py")}
    assert "grd_viz/app/dashboard.py" in app and app <= names, sorted(app - names)
    shipped = {f"grd_viz/{p.relative_to(ROOT)}" for p in (ROOT / "models").glob("*/checkpoint.pt")}
    expected = {f"grd_viz/models/{m}/checkpoint.pt" for m in ("HalfCheetah-grd-s0", "HalfCheetah-rrd-unbiased-s1",
                                                               "CausalChain-grd-s0", "Ant-grd-s0",
                                                               "Ant-rrd-unbiased-s1")}
    assert shipped == expected and shipped <= names, (sorted(shipped ^ expected), sorted(shipped - names))
    assert not [n for n in names if n.startswith(("tests/", "bench/", "docs/")) or "buffer-" in n or n.endswith(".rrd")]
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "grd-viz = grd_viz.cli:main" in zipfile.ZipFile(next(tmp_path.glob("*.whl"))).read(entry).decode()
