"""Read a Rerun recording back with rerun's own reader (`rerun.chunk.RrdReader`), so tests
check what a viewer would load instead of searching the file's bytes."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def read_rrd(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Every row logged per entity path ("/world/rope", ...), each row a dict of its columns
    (timelines such as "frame", and components such as "LineStrips3D:strips")."""
    import rerun as rr

    rows: dict[str, list[dict[str, Any]]] = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        rows.setdefault(chunk.entity_path, []).extend(chunk.to_record_batch().to_pylist())
    return rows


def by_frame(rows: list[dict[str, Any]], column: str, timeline: str = "frame") -> list[Any]:
    """The values of one component, ordered by a sequence timeline (rows without it skipped)."""
    timed = [r for r in rows if r.get(timeline) is not None and r.get(column) is not None]
    return [r[column] for r in sorted(timed, key=lambda r: r[timeline])]
