"""The checkpoint file: one ``.pt`` of plain data, written atomically, read safely.

A checkpoint is a dict of plain types only (str, int, float, bool, None, list, dict, tensors), so
it loads with ``torch.load(weights_only=True)``: nothing in a file can run code. This module owns
the file: its format and version, the digest of its content, the guards a file passes before it is
read (a zip that declares more than it holds, a pickle), and the one migration of older shapes; the
checks of its content as data are :mod:`grd_viz.store.contents`'.
What the sections mean, and how a run becomes one and comes back from one, is
:mod:`grd_viz.learn.runstate`'s. The replay buffer is not in the checkpoint: it is saved beside it
as ``buffer-<step>.npz`` (:mod:`grd_viz.store.runfolder`).

Format versions: 2 has a ``digest`` (sha256 of every other key, :func:`content_digest`), checked
before anything is read from the file; 1 has none. Every file is brought to the one shape this
version writes by :func:`migrate`, right after it is read, so no reader sees another.
"""

from __future__ import annotations

import os
import pickle
import platform
import stat
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from grd_viz import __version__
from grd_viz.config import TrainConfig
from grd_viz.envs.make import EnvSpec
from grd_viz.errors import CheckpointError
from grd_viz.store.atomic import open_atomic
from grd_viz.store.contents import Invalid, validate

FORMAT = "grd-viz-checkpoint"
#: 2: a ``digest`` of the content, checked on load. 1: no digest (read through :func:`migrate`).
FORMAT_VERSION = 2
REQUIRED = ("format_version", "versions", "config", "method", "env", "counters", "models", "optimizers",
            "masks", "history", "eval", "rng")
DIGEST = "digest"


def content_digest(data: dict[str, Any]) -> str:
    """``sha256:<hex>`` of a checkpoint's content: every key but ``digest`` itself, in sorted key
    order, each value with its type (a tensor's dtype, shape and bytes). A flipped bit anywhere
    in the models, masks, history or counters changes it."""
    import hashlib

    h = hashlib.sha256()

    def feed(x: Any) -> None:
        if isinstance(x, dict):
            h.update(b"d%d" % len(x))
            for k in sorted(x, key=str):
                feed(str(k))
                feed(x[k])
        elif isinstance(x, (list, tuple)):
            h.update(b"l%d" % len(x))
            for v in x:
                feed(v)
        elif torch.is_tensor(x):
            t = x.detach().cpu().contiguous()
            h.update(f"t{t.dtype}{tuple(t.shape)}".encode())
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
        elif isinstance(x, str):
            b = x.encode()
            h.update(b"s%d:" % len(b) + b)
        elif isinstance(x, bool) or x is None:
            h.update(repr(x).encode())
        elif isinstance(x, int):
            h.update(b"i%d" % x)
        elif isinstance(x, float):
            h.update(b"f" + x.hex().encode())
        else:
            raise TypeError(f"a checkpoint holds plain data only, not {type(x).__name__}")

    feed({k: v for k, v in data.items() if k != DIGEST})
    return "sha256:" + h.hexdigest()


def seal(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` with its ``digest`` set (what :func:`save_atomic` does before a save)."""
    data[DIGEST] = content_digest(data)
    return data


def library_versions() -> dict[str, str]:
    import gymnasium

    try:
        import mujoco
        mj = mujoco.__version__
    except ImportError:  # pragma: no cover - mujoco is a dependency
        mj = "absent"
    return {"grd_viz": __version__, "torch": torch.__version__.split("+")[0], "gymnasium": gymnasium.__version__,
            "mujoco": mj, "numpy": np.__version__, "python": platform.python_version()}


def payload_bytes(payload: Any) -> int:
    """About the size of ``payload`` as torch.save writes it (its tensors' bytes and a margin)."""
    if isinstance(payload, dict):
        return sum(payload_bytes(v) for v in payload.values()) + 64
    if isinstance(payload, (list, tuple)):
        return sum(payload_bytes(v) for v in payload) + 16
    if torch.is_tensor(payload):
        return payload.numel() * payload.element_size() + 192
    return 32


def save_atomic(payload: dict[str, Any], path: str | os.PathLike) -> None:
    """torch.save to ``path.tmp`` in the same folder, fsync, then rename over ``path``. A checkpoint
    of the current format is sealed first: its digest is that of what is written."""
    if isinstance(payload,
                  dict) and payload.get("format") == FORMAT and payload.get("format_version") == FORMAT_VERSION:
        seal(payload)
    with open_atomic(path) as f:
        torch.save(payload, f)


def migrate(data: dict[str, Any], version: int) -> dict[str, Any]:
    """A checkpoint as this version writes it, whatever wrote it: the one place older shapes are
    read. Format 1 (before ``sparsity_scale``) keeps the L_sp it was trained with: absolute
    weights, and for a task outside Table A2 the weights it then had by default. Sections added
    since the format began are filled as a run without them would have written them: no
    ``created`` time, no evidence, an evaluation history without greedy masks, c^{s->pi} or
    evidence. The file itself is not rewritten."""
    from grd_viz.config import DEFAULT_SPARSITY, SYNTHETIC_SPARSITY, in_table_a2, task_name

    data = dict(data)
    config = data.get("config")
    if version == 1 and isinstance(config, dict) and "sparsity_reduce" in config and "sparsity_scale" not in config:
        config = {**config, "sparsity_scale": "none"}
        env = config.get("env", TrainConfig.env)
        if config.get("sparsity") is None and not in_table_a2(env):
            chain = task_name(env).startswith("CausalChain")
            config["sparsity"] = list(SYNTHETIC_SPARSITY if chain else DEFAULT_SPARSITY)
        data["config"] = config
    data.setdefault("created", None)
    data.setdefault("evidence", None)
    if isinstance(data.get("history"), dict):
        history = dict(data["history"])
        history.setdefault("greedy", {})
        history.setdefault("compact", torch.zeros(0, dtype=torch.uint8))
        history.setdefault("evidence", {})
        data["history"] = history
    if isinstance(data.get("masks"), dict):
        data["masks"] = {"compact": None, **data["masks"]}
    return data


def _refuse(path: Path, reason: str) -> CheckpointError:
    return CheckpointError(f"{path}: {reason}")


#: A torch checkpoint is a zip of stored (uncompressed) entries: its data cannot be much larger than
#: the file. A zip that declares more (a "zip bomb") is refused before anything is inflated.
MAX_INFLATION = 2.0
MAX_ENTRIES = 100_000


def _read_guard(path: Path) -> None:
    """Refuse, cheaply, what cannot be a checkpoint: no regular file, unreadable, empty, not a
    torch file, or a zip declaring far more data than it holds."""
    if not path.exists():
        raise _refuse(path, "no such file")
    try:
        st = path.stat()
    except OSError as e:
        raise _refuse(path, f"cannot be read ({e.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise _refuse(path, "is not a file")
    try:
        with open(path, "rb") as f:
            head = f.read(4)
    except OSError as e:
        raise _refuse(path, f"cannot be read ({e.strerror})") from None
    if not head:
        raise _refuse(path, "is empty (not a checkpoint)")
    if not (head.startswith(b"PK") or head[:1] == b"\x80"):  # a torch zip archive, or a legacy pickle
        raise _refuse(path, "is not a torch file (not a checkpoint)")
    if head.startswith(b"PK"):
        try:
            with zipfile.ZipFile(path) as z:
                infos = z.infolist()
        except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError):  # a damaged header
            raise _refuse(path, "is truncated or not a torch file") from None
        declared = sum(i.file_size for i in infos)
        if len(infos) > MAX_ENTRIES or declared > MAX_INFLATION * st.st_size + (1 << 20):
            raise _refuse(path, f"declares {declared / 2**20:.0f} MiB of data in a {st.st_size / 2**20:.1f} MiB file "
                                f"(a compressed archive, not a torch checkpoint); refused")


@dataclass
class Payload:
    """A checkpoint file read and checked as plain data (what :func:`read_checkpoint` returns):
    its format version, its config and env as typed objects, and the payload's sections."""

    path: Path
    version: int
    config: TrainConfig
    env: EnvSpec
    data: dict[str, Any]


def read_checkpoint(path: str | os.PathLike) -> Payload:
    """Read a checkpoint file and check it as data; any problem is a one-line CheckpointError
    naming the file.

    Always ``torch.load(weights_only=True)``: a file holding anything but plain data (a pickle that
    would run code) is refused before anything in it runs. A format-2 file's digest is checked
    before anything is read from it; then every section's structure, types, shapes (against the
    env's dims) and finiteness. Whether the weights fit the config's networks is
    :func:`grd_viz.learn.runstate.load_checkpoint`'s to check: it builds them.
    """
    path = Path(path)
    _read_guard(path)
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
    except MemoryError:
        raise _refuse(path, "needs more memory to read than this machine has") from None
    except Exception as e:  # anything else torch raises on garbage
        raise _refuse(path, f"is not a torch file ({type(e).__name__})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise _refuse(path, "is not a grd-viz checkpoint")
    version = data.get("format_version")
    if type(version) is not int or version < 1:
        raise _refuse(path, f"has an unknown format version {version!r:.40}")
    if version > FORMAT_VERSION:
        raise _refuse(path, f"was written by a newer grd-viz (format {version}; this one reads up to "
                            f"{FORMAT_VERSION}): upgrade grd-viz")
    if version >= 2:  # before anything is read from it: a damaged file would mislead every check below
        stored = data.get(DIGEST)
        if not isinstance(stored, str):
            raise _refuse(path, "is incomplete (missing its digest)")
        try:
            actual = content_digest(data)
        except TypeError as e:
            raise _refuse(path, str(e)) from None
        if actual != stored:
            raise _refuse(path, "is damaged: its content does not match its digest")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise _refuse(path, f"is incomplete (missing {', '.join(missing)})")
    data = migrate(data, version)
    try:
        config, env = validate(data)
    except Invalid as e:
        raise _refuse(path, str(e)) from None
    return Payload(path, version, config, env, data)


def refuse(path: Path, reason: str) -> CheckpointError:
    """The one-line error of a checkpoint that cannot be used (for the checks above this layer)."""
    return _refuse(path, reason)
