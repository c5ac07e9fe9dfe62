"""The models that ship in the repository's ``models/`` folder, and which one is the default."""

from __future__ import annotations

from pathlib import Path

from .errors import GrdVizError

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
#: Preference order for commands run without a checkpoint argument.
DEFAULT_MODELS = ("HalfCheetah-grd-s0/checkpoint.pt", "CausalChain-grd-s0/checkpoint.pt")


def default_checkpoint() -> Path:
    for rel in DEFAULT_MODELS:
        p = MODELS_DIR / rel
        if p.exists():
            return p
    raise GrdVizError(f"no checkpoint given and no shipped model found in {MODELS_DIR}: "
                      f"pass a checkpoint path, or train one with 'grd-viz train'")
