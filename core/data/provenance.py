"""Provenance: which code made a derived file or a revision, and when.

`code_version()` is stamped into derived/provenance.json and every revision; `now()` is the
timestamp format of every record the dataset keeps.
"""

from __future__ import annotations

import functools
import subprocess
import time
from pathlib import Path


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
