"""Ordered rope skeletons: the `Skeleton` container and arc-length resampling to N particles.

`resample(nodes, n)` is what the app's "Apply" calls after a person edits skeleton nodes, so it
lives here with no heavy imports.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def arc_length(nodes: np.ndarray) -> np.ndarray:
    """Cumulative arc length (M,) along an ordered polyline (M, D), starting at 0."""
    nodes = np.asarray(nodes, dtype=np.float64)
    if len(nodes) == 0:
        return np.zeros(0)
    seg = np.linalg.norm(np.diff(nodes, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def arc_fraction(nodes: np.ndarray) -> np.ndarray:
    """Arc length of every node as a fraction of the total, in [0, 1]."""
    s = arc_length(nodes)
    total = s[-1] if len(s) else 0.0
    return s / total if total > 0 else np.zeros_like(s)


def resample(nodes: np.ndarray, n: int) -> np.ndarray:
    """Resample an ordered polyline (M, D) to n points evenly spaced in arc length (ends kept).

    Index i of the result is always the fraction i / (n - 1) of the rope's length.
    """
    nodes = np.asarray(nodes, dtype=np.float64)
    if nodes.ndim != 2 or len(nodes) < 2:
        raise ValueError(f"resample needs an (M, D) polyline with M >= 2, got shape {nodes.shape}")
    if n < 2:
        raise ValueError(f"resample needs n >= 2, got {n}")
    s = arc_length(nodes)
    if s[-1] <= 0:
        raise ValueError("resample got a polyline of zero length")
    keep = np.concatenate([[True], np.diff(s) > 0])
    s, pts = s[keep], nodes[keep]
    targets = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(targets, s, pts[:, k]) for k in range(pts.shape[1])], axis=1)


def point_fraction(nodes: np.ndarray, point: np.ndarray) -> float:
    """Arc-length fraction of the polyline point closest to `point`."""
    nodes = np.asarray(nodes, dtype=np.float64)
    point = np.asarray(point, dtype=np.float64)
    s = arc_length(nodes)
    best, best_s = np.inf, 0.0
    for i in range(len(nodes) - 1):
        a, b = nodes[i], nodes[i + 1]
        ab = b - a
        L2 = float(ab @ ab)
        t = 0.0 if L2 == 0 else float(np.clip((point - a) @ ab / L2, 0.0, 1.0))
        d = float(np.linalg.norm(a + t * ab - point))
        if d < best:
            best, best_s = d, s[i] + t * (s[i + 1] - s[i])
    return best_s / s[-1] if s[-1] > 0 else 0.0


@dataclass
class Skeleton:
    """Ordered 3D skeleton nodes (M, 3) end to end, and crossings as arc-length fractions."""

    nodes: np.ndarray
    crossings: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "nodes": np.asarray(self.nodes, dtype=float).tolist(),
            "crossings": [c.to_dict() for c in self.crossings],
        }

    @classmethod
    def from_dict(cls, d: dict) -> Skeleton:
        from core.perception.result import Crossing

        nodes = np.asarray(d["nodes"], dtype=np.float64).reshape(-1, 3)
        return cls(nodes=nodes, crossings=[Crossing.from_dict(c) for c in d.get("crossings", [])])
