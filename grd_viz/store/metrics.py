"""A run's metrics.jsonl, written and read side by side. The trainer appends one JSON record a
line (:class:`MetricsLog`), each whole or not at all. The viewers read a file anything may have
touched (:func:`read_metrics_file`): a line that is not a JSON record of the trainer's shape
(garbage, bytes that are not UTF-8, a half-written last line of a live run, a record without its
``kind`` or ``step``) is skipped and counted, never raised."""

from __future__ import annotations

import errno
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from grd_viz.store import runfolder
from grd_viz.store.atomic import write_atomic


class MetricsLog:
    """metrics.jsonl: appended line by line, each line whole or not at all (a write the disk cuts
    short is taken back). On resume the lines up to the checkpoint's step are kept (from
    ``source``, the resumed run's file) and later ones, and unreadable ones, are cut."""

    def __init__(self, path: Path, keep_until: int | None = None, source: Path | None = None,
                 last_step: int | None = None):
        self.path, self.last_step = path, last_step
        source = source or path
        if keep_until is not None and source.exists():
            kept = [json.dumps(r) for r in read_metrics_file(source).records if r["step"] <= keep_until]
            write_atomic(path, "".join(l + "\n" for l in kept).encode())  # a kill here keeps the old lines
        else:
            path.write_text("")
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND)

    def write(self, record: dict[str, Any]) -> None:
        clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in record.items()}
        line = (json.dumps(clean) + "\n").encode()
        end = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            if os.write(self._fd, line) != len(line):
                raise OSError(errno.ENOSPC, "No space left on device")
        except OSError as e:
            try:
                os.ftruncate(self._fd, end)  # no half line
            except OSError:
                pass
            raise runfolder.write_failed(self.path.parent, e, self.path.name, len(line), self.last_step) from None

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


@dataclass
class MetricsFile:
    records: list[dict[str, Any]] = field(default_factory=list)
    skipped: int = 0  # lines that were not readable records


def clean_record(obj: Any) -> dict[str, Any] | None:
    """The record as the views may use it, or None: ``kind`` a string, ``step`` an integer >= 0;
    scalar values numbers or null (a string or bool where a number belongs is dropped; a
    non-finite number becomes null); dicts and lists (curves, P(edge)) are kept as they are."""
    if not isinstance(obj, dict):
        return None
    kind, step = obj.get("kind"), obj.get("step")
    if not isinstance(kind, str) or type(step) is not int or step < 0:
        return None
    out: dict[str, Any] = {"kind": kind, "step": step}
    for k, v in obj.items():
        if k in out:
            continue
        if v is None or isinstance(v, (dict, list)):
            out[k] = v
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[k] = v if math.isfinite(v) else None
    return out


def read_metrics_file(path: str | Path) -> MetricsFile:
    out = MetricsFile()
    p = Path(path)
    if not p.is_file():
        return out
    try:
        raw = p.read_bytes()
    except OSError:
        return out
    for line in raw.splitlines():
        if not line.strip():
            continue
        try:
            rec = clean_record(json.loads(line.decode("utf-8")))
        except (UnicodeDecodeError, ValueError, RecursionError):
            rec = None
        if rec is None:
            out.skipped += 1
        else:
            out.records.append(rec)
    return out
