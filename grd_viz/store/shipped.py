"""The models that ship with grd-viz and which one is the default, and where the dashboard app
lives: the repository's ``models/`` and ``app/`` in a checkout (or an editable install), and the
same folders inside the package (``grd_viz/models``, ``grd_viz/app``) in an installed wheel."""

from __future__ import annotations

from pathlib import Path

import grd_viz
from grd_viz.errors import GrdVizError

_PACKAGE = Path(grd_viz.__file__).resolve().parent


def _installed_or_checkout(name: str) -> Path:
    inside = _PACKAGE / name  # a wheel maps the repository's folder here (pyproject's package-dir)
    return inside if inside.is_dir() else _PACKAGE.parent / name


MODELS_DIR = _installed_or_checkout("models")
APP_DIR = _installed_or_checkout("app")
#: What ``grd-viz dashboard`` tells the app it starts, through these environment variables: the
#: folder it was given, "1" where the sidebar may open folders outside it (--any-folder), and the
#: modules named with --env-module (comma-separated).
DASHBOARD_FOLDER = "GRD_VIZ_FOLDER"
DASHBOARD_ANY_FOLDER = "GRD_VIZ_ANY_FOLDER"
DASHBOARD_ENV_MODULES = "GRD_VIZ_ENV_MODULES"
#: Preference order for commands run without a checkpoint argument.
DEFAULT_MODELS = ("HalfCheetah-grd-s0/checkpoint.pt", "CausalChain-grd-s0/checkpoint.pt")


def default_checkpoint() -> Path:
    for rel in DEFAULT_MODELS:
        p = MODELS_DIR / rel
        if p.exists():
            return p
    raise GrdVizError(f"no checkpoint given and no shipped model found in {MODELS_DIR}: "
                      f"pass a checkpoint path, or train one with 'grd-viz train'")
