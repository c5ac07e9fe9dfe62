"""Static images of any figure: PNG, SVG and PDF through plotly's kaleido, which drives a Chromium."""

from __future__ import annotations

import plotly.graph_objects as go

STATIC_FORMATS = (".png", ".svg", ".pdf")
CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome")


def write_static(fig: go.Figure, path, width: int | None = None, height: int | None = None, scale: float = 2.0) -> None:
    """PNG / SVG / PDF through plotly's kaleido, which drives a Chromium; Debian's chromium is used
    when no browser is configured (kaleido reads it from BROWSER_PATH, set here for this process).
    A missing piece is a GrdVizError saying which."""
    import os
    from pathlib import Path

    from grd_viz.errors import GrdVizError

    try:
        import kaleido  # noqa: F401
    except ImportError:
        raise GrdVizError(f"{path}: static images need kaleido (pip install kaleido); or write .html") from None
    if not os.environ.get("BROWSER_PATH"):
        found = next((c for c in CHROMIUM_CANDIDATES if Path(c).exists()), None)
        if found is None:
            raise GrdVizError(f"{path}: static images need a Chromium for kaleido (apt install chromium, or set "
                              f"BROWSER_PATH); or write .html")
        os.environ["BROWSER_PATH"] = found
    try:
        fig.write_image(str(path), width=width, height=height, scale=scale if str(path).endswith(".png") else 1)
    except Exception as e:  # kaleido / the browser failing: one line, not its traceback
        raise GrdVizError(f"{path}: static export failed ({type(e).__name__}: "
                          f"{str(e).splitlines()[0] if str(e) else ''})") from None
