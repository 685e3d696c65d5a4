"""Provenance: which code made a derived file or a revision, from what, and when.

`code_version()` is stamped into derived/provenance.json and every revision; `now()` is the
timestamp format of every record the dataset keeps.
"""

from __future__ import annotations

import functools
import subprocess
import time
from pathlib import Path
from typing import Any

from core.data.atomic import atomic_write_json
from core.data.files import read_json
from core.data.jsonable import to_jsonable
from core.data.locking import file_lock

PROVENANCE_FILE = "provenance.json"  # in a demo's derived/


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """'ropetwin <version>' plus the short git commit when run from a checkout."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        ver = version("ropetwin")
    except PackageNotFoundError:
        ver = "unknown"
    root = Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        return f"ropetwin {ver}+g{sha}"
    except (OSError, subprocess.SubprocessError):
        return f"ropetwin {ver}"


def now() -> str:
    """Local time as ISO 8601 with offset, e.g. 2026-12-16T10:04:31+0100."""
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def read_provenance(demo_path: Path) -> dict[str, Any]:
    """derived/provenance.json: {stage: {"code_version", "time", "revision", "params", ...}}."""
    file = demo_path / "derived" / PROVENANCE_FILE
    return read_json(file) if file.exists() else {}


def record_provenance(
    demo_path: Path,
    stage: str,
    params: dict[str, Any] | None = None,
    revision: int | None = None,
    **extra: Any,
) -> None:
    """Record which code, parameters and revision produced derived/<stage> output."""
    with file_lock(demo_path / ".lock"):
        doc = read_provenance(demo_path)
        doc[stage] = to_jsonable(
            {
                "code_version": code_version(),
                "time": now(),
                "revision": revision,
                "params": params or {},
                **extra,
            }
        )
        atomic_write_json(demo_path / "derived" / PROVENANCE_FILE, doc)
