"""The checkpoint format: one ``.pt`` file of plain data, written atomically, loaded safely.

A checkpoint is a dict of plain types only (str, int, float, bool, None, list, dict, tensors),
so it loads with ``torch.load(weights_only=True)``: nothing in a file can run code. Keys
(format version 1):

``format``, ``format_version``  "grd-viz-checkpoint", 1
``versions``            grd_viz / torch / gymnasium / mujoco / numpy / python versions that wrote it
``created``             ISO time of writing
``config``              :class:`~grd_viz.config.TrainConfig` as a dict (everything to rebuild)
``method``              redistribution method ("grd", ...)
``env``                 id, kwargs, episode limit, obs/act dims, action bounds, labels, true masks
``counters``            step, episodes, updates
``models``              state dicts: ``redistributor`` (phi_cau, phi_rew, phi_dyn), ``sac``
``optimizers``          Adam state dicts, by name
``masks``               ``logits`` / ``probs`` / ``greedy`` per mask (s2r, a2r, s2s, a2s), and
                        ``compact`` (c^{s->pi}); None for a method without masks
``history``             per evaluation: step, eval return (mean, std), reward correlation and
                        error, edge probabilities of every mask (s2s / a2s as float16)
``eval``                last and best eval return
``rng``                 torch and numpy generator states (for --resume)

The replay buffer is not in the checkpoint (it would dwarf the models): it is saved beside it as
``buffer.npz`` (see :mod:`grd_viz.buffer`), and ``--resume`` uses it when its step matches.
"""

from __future__ import annotations

import os
import pickle
import platform
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from . import __version__
from .atomic import open_atomic
from .causal import MASK_NAMES, mask_shapes
from .config import TrainConfig
from .envs.make import EnvSpec
from .errors import CheckpointError, GrdVizError

FORMAT = "grd-viz-checkpoint"
FORMAT_VERSION = 1
REQUIRED = ("format_version", "versions", "config", "method", "env", "counters", "models", "optimizers",
            "masks", "history", "eval", "rng")


def library_versions() -> dict[str, str]:
    import gymnasium

    try:
        import mujoco
        mj = mujoco.__version__
    except ImportError:  # pragma: no cover - mujoco is a dependency
        mj = "absent"
    return {"grd_viz": __version__, "torch": torch.__version__.split("+")[0], "gymnasium": gymnasium.__version__,
            "mujoco": mj, "numpy": np.__version__, "python": platform.python_version()}


def save_atomic(payload: dict[str, Any], path: str | os.PathLike) -> None:
    """torch.save to ``path.tmp`` in the same folder, fsync, then rename over ``path``."""
    with open_atomic(path) as f:
        torch.save(payload, f)


@dataclass
class Checkpoint:
    """A loaded, validated checkpoint. ``agent()`` rebuilds the models from the stored config."""

    path: Path
    data: dict[str, Any]
    config: TrainConfig
    env: EnvSpec

    @property
    def step(self) -> int:
        return int(self.data["counters"]["step"])

    @property
    def method(self) -> str:
        return str(self.data["method"])

    @property
    def masks(self) -> dict[str, Any] | None:
        return self.data["masks"]

    @property
    def history(self) -> dict[str, Any]:
        return self.data["history"]

    @property
    def obs_labels(self) -> list[str]:
        return self.env.obs_labels

    @property
    def act_labels(self) -> list[str]:
        return self.env.act_labels

    def reward_parents(self) -> tuple[list[str], list[str]]:
        """Labels of the state and action dims the greedy masks keep as parents of r_t."""
        if self.masks is None:
            return [], []
        g = self.masks["greedy"]
        return ([l for l, m in zip(self.obs_labels, g["s2r"].tolist()) if m > 0.5],
                [l for l, m in zip(self.act_labels, g["a2r"].tolist()) if m > 0.5])

    def agent(self, with_optimizers: bool = False):
        from .agent import Agent

        agent = Agent(self.config, self.env)
        agent.load_state(self.data["models"], self.data["optimizers"] if with_optimizers else None)
        return agent


def _refuse(path: Path, reason: str) -> CheckpointError:
    return CheckpointError(f"{path}: {reason}")


def load_checkpoint(path: str | os.PathLike) -> Checkpoint:
    """Load and validate a checkpoint; any problem is a one-line CheckpointError naming the file.

    Always ``torch.load(weights_only=True)``: a file holding anything but plain data (a pickle that
    would run code) is refused before anything in it runs.
    """
    path = Path(path)
    if not path.exists():
        raise _refuse(path, "no such file")
    if not path.is_file():
        raise _refuse(path, "is not a file")
    with open(path, "rb") as f:
        head = f.read(4)
    if not (head.startswith(b"PK") or head[:1] == b"\x80"):  # a torch zip archive, or a legacy pickle
        raise _refuse(path, "is not a torch file (not a checkpoint)")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        raise _refuse(path, "holds objects other than plain data (a pickle that could run code); refused") from None
    except (EOFError, zipfile.BadZipFile) as e:
        raise _refuse(path, f"is truncated or corrupt ({type(e).__name__})") from None
    except RuntimeError as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        if "central directory" in msg or "zip archive" in msg or "PytorchStreamReader" in msg:
            raise _refuse(path, "is truncated or not a torch file") from None
        raise _refuse(path, f"cannot be read: {msg}") from None
    except Exception as e:  # anything else torch raises on garbage
        raise _refuse(path, f"is not a torch file ({type(e).__name__})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise _refuse(path, "is not a grd-viz checkpoint")
    version = data.get("format_version")
    if not isinstance(version, int) or version < 1:
        raise _refuse(path, f"has an unknown format version {version!r}")
    if version > FORMAT_VERSION:
        raise _refuse(path, f"was written by a newer grd-viz (format {version}; this one reads up to "
                            f"{FORMAT_VERSION}): upgrade grd-viz")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise _refuse(path, f"is incomplete (missing {', '.join(missing)})")
    try:
        config = TrainConfig.from_dict(data["config"])
        env = EnvSpec(**data["env"])
    except (GrdVizError, TypeError) as e:
        raise _refuse(path, f"has an invalid config: {e}") from None
    if len(env.obs_labels) != env.obs_dim or len(env.act_labels) != env.act_dim:
        raise _refuse(path, "has labels that do not match its dimensions")
    if data["masks"] is not None:
        shapes = mask_shapes(env.obs_dim, env.act_dim)
        for kind in ("logits", "probs", "greedy"):
            for name in MASK_NAMES:
                t = data["masks"].get(kind, {}).get(name)
                want = shapes[name] + ((2,) if kind == "logits" else ())
                if not torch.is_tensor(t) or tuple(t.shape) != want:
                    got = tuple(t.shape) if torch.is_tensor(t) else type(t).__name__
                    raise _refuse(path, f"mask {kind}/{name} has shape {got}, its config needs {want}")
    ckpt = Checkpoint(path=path, data=data, config=config, env=env)
    try:  # rebuild every model from the stored config alone; strict shapes
        ckpt.agent(with_optimizers=True)
    except (RuntimeError, KeyError, ValueError) as e:
        first = str(e).strip().splitlines()
        raise _refuse(path, f"its weights do not match its config ({first[1].strip() if len(first) > 1 else first[0]})") from None
    return ckpt
