"""Read an .rrd file back (rerun.chunk.RrdReader) into plain per-entity rows, for the tests."""

from __future__ import annotations

from collections import defaultdict


def read_rrd(path) -> dict[str, list[dict]]:
    """entity path -> list of rows; each row a dict of column -> value (static rows included)."""
    from rerun.chunk import RrdReader

    out: dict[str, list[dict]] = defaultdict(list)
    for ch in RrdReader(str(path)).stream().to_chunks():
        d = ch.to_record_batch().to_pydict()
        n = ch.num_rows
        for i in range(n):
            row = {k: v[i] for k, v in d.items() if k != "rerun.controls.RowId"}
            row["_static"] = ch.is_static
            out[ch.entity_path].append(row)
    return dict(out)


def recording_ids(path) -> list[str]:
    from rerun.chunk import RrdReader

    return [e.recording_id for e in RrdReader(str(path)).recordings()]


def scalar_series(rows: list[dict], timeline: str = "step") -> list[tuple[int, float]]:
    """(time, value) of every non-static Scalars row, sorted by time."""
    pts = [(r[timeline], r["Scalars:scalars"][0]) for r in rows if not r["_static"] and "Scalars:scalars" in r]
    return sorted(pts)


def vector_series(rows: list[dict], timeline: str = "step") -> list[tuple[int, list[float]]]:
    """(time, the row's scalar batch) of every non-static Scalars row: an entity of several series."""
    pts = [(r[timeline], list(r["Scalars:scalars"])) for r in rows if not r["_static"] and "Scalars:scalars" in r]
    return sorted(pts)
