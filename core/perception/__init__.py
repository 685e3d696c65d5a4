"""Snapshot perception: fused cloud, table plane, skeleton, crossings, 100 particles.

Public API: `load_snapshot`, `perceive`, `trace_mask`, `PerceptionResult`, `Crossing`,
`PerceptionError`. Imports are lazy so that `ropetwin --help` never loads open3d.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "load_snapshot": ("core.perception.pipeline", "load_snapshot"),
    "perceive": ("core.perception.pipeline", "perceive"),
    "trace_mask": ("core.perception.trace", "trace_mask"),
    "PerceptionResult": ("core.perception.result", "PerceptionResult"),
    "Crossing": ("core.perception.skeleton", "Crossing"),
    "Skeleton": ("core.perception.skeleton", "Skeleton"),
    "PerceptionError": ("core.perception.errors", "PerceptionError"),
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'core.perception' has no attribute {name!r}")
    module, attr = _EXPORTS[name]
    value = getattr(import_module(module), attr)
    globals()[name] = value
    return value
