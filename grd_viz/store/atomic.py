"""Atomic file writes: a run killed mid-write leaves the previous file whole."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from grd_viz.errors import GrdVizError


@contextmanager
def open_atomic(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """Write to ``path.tmp`` in the same folder, fsync, then rename over ``path``. On an error
    the temporary file is removed and ``path`` is left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: str | os.PathLike, data: bytes) -> None:
    """``data`` into ``path`` through :func:`open_atomic`."""
    with open_atomic(path) as f:
        f.write(data)


def check_output(path: str | os.PathLike, flag: str = "-o") -> Path:
    """Refuse, before any work, an output file the command could not write: its folder missing,
    not a folder, or not writable (found by creating and removing a probe file there, which also
    tells a read-only filesystem, and a root user, apart)."""
    import tempfile

    path = Path(path)
    parent = path.parent
    if not parent.exists():
        raise GrdVizError(f"{flag} {path}: folder {parent} does not exist")
    if not parent.is_dir():
        raise GrdVizError(f"{flag} {path}: {parent} is not a folder")
    if path.is_dir():
        raise GrdVizError(f"{flag} {path}: is a folder; name a file")
    try:
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".grd-viz-probe-"):
            pass
    except OSError as e:
        raise GrdVizError(f"{flag} {path}: folder {parent} cannot be written ({e.strerror}): "
                          f"name a file in a folder you can write") from None
    return path


def written(path: str | os.PathLike, write, flag: str = "-o") -> None:
    """``write(path)``, an OSError of which (the disk full, the folder gone) is one line."""
    try:
        write(path)
    except OSError as e:
        Path(str(path) + ".tmp").unlink(missing_ok=True)
        raise GrdVizError(f"{flag} {path}: cannot be written ({e.strerror or e})") from None
