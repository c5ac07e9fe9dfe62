"""Reading a run's metrics.jsonl, a file anything may have touched: a line that is not a JSON
record of the trainer's shape (garbage, bytes that are not UTF-8, a half-written last line of a
live run, a record without its ``kind`` or ``step``) is skipped and counted, never raised."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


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
