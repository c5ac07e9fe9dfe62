"""Dashboard speed: each page opened on a checkpoint for the first time and again (cached), through
Streamlit's AppTest (the app's own script runs, no browser), side by side.

    python bench/dashboard.py [FOLDER]   (default: the shipped models/)

Target: a page on an already seen checkpoint well under a second.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from streamlit.testing.v1 import AppTest

APP = str(Path(__file__).resolve().parent.parent / "app" / "dashboard.py")
PAGES = ["views/runs.py", "views/graph.py", "views/masks.py", "views/rewards.py", "views/compare.py",
         "views/training.py"]


def main() -> None:
    folder = sys.argv[1] if len(sys.argv) > 1 else str(Path(APP).parent.parent / "models")
    os.environ["GRD_VIZ_FOLDER"] = folder
    at = AppTest.from_file(APP, default_timeout=600)
    t = time.perf_counter()
    at.run()
    print(f"folder {folder}; first load of the app: {time.perf_counter() - t:.2f} s")
    chosen = at.session_state["chosen"]
    print(f"checkpoint {chosen}")
    worst = 0.0
    for page in PAGES:
        times = []
        for _ in range(2):
            t = time.perf_counter()
            at.switch_page(page).run()
            times.append(time.perf_counter() - t)
            assert not at.exception, at.exception
        worst = max(worst, times[1])
        print(f"{page:20s} first {times[0]:6.2f} s   again {times[1]:6.3f} s   ({times[0] / times[1]:.0f}x)")
    print(f"slowest page on a seen checkpoint: {worst:.3f} s (target well under 1 s)")


if __name__ == "__main__":
    main()
