"""Ordered rope skeletons: the `Skeleton` and its `Crossing`s (arc-length fractions).

Arc length and resampling are core.data.polyline's; this module adds the skeleton types and
`point_fraction`, with no heavy imports.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.data.polyline import cumulative_arc_length


def point_fraction(nodes: np.ndarray, point: np.ndarray) -> float:
    """Arc-length fraction of the polyline point closest to `point`."""
    nodes = np.asarray(nodes, dtype=np.float64)
    point = np.asarray(point, dtype=np.float64)
    s = cumulative_arc_length(nodes)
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
class Crossing:
    """One crossing: arc-length fractions of the upper and lower strand, 3D position, confidence."""

    s_over: float
    s_under: float
    position: np.ndarray
    confidence: float

    def to_dict(self) -> dict:
        return {
            "s_over": float(self.s_over),
            "s_under": float(self.s_under),
            "position": [float(v) for v in np.asarray(self.position).reshape(3)],
            "confidence": float(self.confidence),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Crossing:
        return cls(
            s_over=float(d["s_over"]),
            s_under=float(d["s_under"]),
            position=np.asarray(d["position"], dtype=np.float64).reshape(3),
            confidence=float(d["confidence"]),
        )


@dataclass
class Skeleton:
    """Ordered 3D skeleton nodes (M, 3) end to end, and crossings as arc-length fractions."""

    nodes: np.ndarray
    crossings: list[Crossing] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "nodes": np.asarray(self.nodes, dtype=float).tolist(),
            "crossings": [c.to_dict() for c in self.crossings],
        }

    @classmethod
    def from_dict(cls, d: dict) -> Skeleton:
        nodes = np.asarray(d["nodes"], dtype=np.float64).reshape(-1, 3)
        return cls(nodes=nodes, crossings=[Crossing.from_dict(c) for c in d.get("crossings", [])])
