"""What a benchmark ran on: CPU model and core count, for the results JSON (timings from two
boxes must not be compared unknowingly: this project's dev box changed from Xeon to EPYC)."""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (else what platform knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def describe() -> str:
    """e.g. 'AMD EPYC, 2 cores'."""
    return f"{cpu_model()}, {os.cpu_count()} cores"
