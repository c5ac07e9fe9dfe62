"""Dashboard speed: every page through Streamlit's AppTest (the app's own script, no browser) on the
shipped models: its first paint on the chosen checkpoint, again (warm: what a visitor waits for
when coming back), and after a change of one of its widgets (a new seed is a new rollout), side
by side.

    python bench/dashboard.py [FOLDER] [--sweep FOLDER]   (default: the shipped models/)

Target: the slowest page warm under 2 s on 2 cores. Writes ``bench/out/dashboard.txt``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from streamlit.testing.v1 import AppTest

ROOT = Path(__file__).resolve().parent.parent
APP = str(ROOT / "app" / "dashboard.py")
#: each page and the widget change timed after its warm visit: (kind, key, value)
PAGES = {
    "graph": ("slider", "graph_k", 3),
    "masks": ("radio", "evo_mask", "a2r"),
    "rewards": ("number_input", "rw_seed", 1),
    "dynamics": ("number_input", "dyn_seed", 1),
    "whatif": ("slider", "wi_t", 120),
    "compare": ("selectbox", "cmp_b", None),
    "training": ("slider", "tr_smooth", 0.9),
    "sweep": (None, None, None),
    "runs": ("selectbox", "runs_choice", "CausalChain"),  # last: it changes the chosen checkpoint
}


def _change(at: AppTest, kind: str, key: str, value) -> None:
    widget = getattr(at, kind)(key=key)
    if kind == "selectbox":
        options = list(widget.options)
        pick = next((o for o in options if value is not None and value in o), options[-1])
        widget.select(pick)
    else:
        widget.set_value(value)
    widget.run()


def timed(at: AppTest, action) -> float:
    t = time.perf_counter()
    action()
    assert not at.exception, at.exception
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", default=str(ROOT / "models"))
    a = ap.parse_args()
    os.environ["GRD_VIZ_FOLDER"] = a.folder
    at = AppTest.from_file(APP, default_timeout=600)
    lines = [f"folder {a.folder}; first load of the app: {timed(at, at.run):.2f} s",
             f"checkpoint {at.session_state['chosen']}",
             f"{'page':10s} {'first':>8s} {'warm':>8s} {'changed':>9s}  (the widget changed)"]
    print("\n".join(lines), flush=True)
    worst = ("", 0.0)
    for name, (kind, key, value) in PAGES.items():
        page = f"views/{name}.py"
        first = timed(at, lambda page=page: at.switch_page(page).run())
        at.switch_page("views/runs.py").run()
        warm = timed(at, lambda page=page: at.switch_page(page).run())
        try:
            changed = (timed(at, lambda k=kind, w=key, v=value: _change(at, k, w, v)) if kind is not None
                       else float("nan"))
        except KeyError:  # the page has no such widget here (Compare with one checkpoint of the env)
            changed = float("nan")
        worst = max(worst, (name, warm), key=lambda x: x[1])
        lines.append(f"{name:10s} {first:7.2f}s {warm:7.3f}s {changed:8.2f}s  ({key or '-'})")
        print(lines[-1], flush=True)
    lines.append(f"slowest page warm: {worst[0]} {worst[1]:.3f} s (target under 2 s on 2 cores)")
    print(lines[-1])
    (ROOT / "bench" / "out" / "dashboard.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
