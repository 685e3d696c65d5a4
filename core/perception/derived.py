"""A demo's derived perception files: derived/perception.json and its small summary cache.

Perception owns its result format, so reading and writing a demo's result happens here, not in
the store; `initial_particles` is the rope a playback starts from (the latest correction's
particles, else perception's).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from core.data.atomic import atomic_write_json
from core.data.demo import Demo
from core.data.errors import DemoFormatError
from core.perception.errors import PerceptionError
from core.perception.result import PerceptionResult

PERCEPTION_FILE = "perception.json"
SUMMARY_FILE = "perception_summary.json"


@dataclass(frozen=True)
class PerceptionSummary:
    """What a demo list shows of a perception result: its warnings and crossing confidences."""

    warnings: list[str]
    n_crossings: int
    min_confidence: float  # 1.0 when there is no crossing


def perception_path(demo: Demo) -> Path:
    """derived/perception.json of `demo` (it may not exist yet)."""
    return demo.derived_dir / PERCEPTION_FILE


def read_perception(demo: Demo) -> PerceptionResult | None:
    """The demo's derived PerceptionResult, or None before processing.

    A broken file is bad data: DemoFormatError naming it (REST 422).
    """
    file = perception_path(demo)
    if not file.exists():
        return None
    try:
        return PerceptionResult.from_json(file)
    except PerceptionError as exc:
        raise DemoFormatError(file, exc.reason) from None


def write_perception(demo: Demo, result: PerceptionResult) -> PerceptionSummary:
    """Write derived/perception.json (atomically) and cache its summary, so the first demo list
    need not parse the file back."""
    result.to_json(perception_path(demo))
    return _save_summary(demo, result, _perception_key(demo))


def perception_summary(demo: Demo) -> PerceptionSummary | None:
    """Warnings and crossing confidences of derived/perception.json, without its cloud.

    Listing a dataset needs only these, and reading every perception result (JSON + cloud) is slow
    by the hundred, so they are kept in derived/perception_summary.json, tied to the
    perception file's size and mtime: a newer perception is read again.
    """
    key = _perception_key(demo)
    if key is None:
        return None
    try:
        doc = json.loads((demo.derived_dir / SUMMARY_FILE).read_text())
        if doc.get("key") == key:
            return PerceptionSummary(
                warnings=[str(w) for w in doc["warnings"]],
                n_crossings=int(doc["n_crossings"]),
                min_confidence=float(doc["min_confidence"]),
            )
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        pass  # missing, stale or unreadable: read the perception itself
    res = read_perception(demo)
    return None if res is None else _save_summary(demo, res, key)


def initial_particles(demo: Demo) -> np.ndarray:
    """(N, 3) rope a playback starts from: the latest revision's particles, else perception's."""
    latest = demo.revisions().latest()
    if latest is not None:
        return latest.particles
    res = read_perception(demo)
    if res is None:
        raise DemoFormatError(
            perception_path(demo), "no revision and no perception result yet (run processing)"
        )
    return res.particles


def _perception_key(demo: Demo) -> list[int] | None:
    try:
        st = perception_path(demo).stat()
    except FileNotFoundError:
        return None
    return [st.st_size, st.st_mtime_ns]


def _save_summary(demo: Demo, res: PerceptionResult, key: list[int] | None) -> PerceptionSummary:
    conf = [float(c.confidence) for c in res.crossings]
    out = PerceptionSummary(
        warnings=list(res.diagnostics.warnings),
        n_crossings=len(conf),
        min_confidence=min(conf, default=1.0),
    )
    if key is not None:
        try:
            atomic_write_json(demo.derived_dir / SUMMARY_FILE, {"key": key, **asdict(out)})
        except OSError:
            pass  # read-only or full disk: the summary is a cache, the listing still works
    return out
