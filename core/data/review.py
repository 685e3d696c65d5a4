"""A demo's review state: review.json {"state": unreviewed | reviewed | rejected, "by", "time"}."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from core.data.atomic import atomic_write_json
from core.data.files import read_json
from core.data.provenance import now

REVIEW_STATES = ("unreviewed", "reviewed", "rejected")


def read_review(demo_path: Path) -> dict[str, Any]:
    """The demo's review.json (unreviewed, by nobody, when there is none)."""
    file = demo_path / "review.json"
    if not file.exists():
        return {"state": "unreviewed", "by": None, "time": None}
    return read_json(file)


def write_review(demo_path: Path, state: str, by: str) -> dict[str, Any]:
    """Mark the demo reviewed / rejected / unreviewed (atomic); returns what was written."""
    if state not in REVIEW_STATES:
        raise ValueError(f"review state must be one of {REVIEW_STATES}, got {state!r}")
    doc = {"state": state, "by": str(by), "time": now()}
    atomic_write_json(demo_path / "review.json", doc)
    return doc
