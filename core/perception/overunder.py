"""Over/under at each crossing from depth: which strand's height profile is continuous over it.

Near a crossing the upper strand rises over the lower one, so along the upper strand the rope
top stays high on both sides of the crossing, while the lower strand's visible top (outside the
upper strand's footprint) stays at table-resting height. Colour is not used: ropes are often one
colour. The confidence grows with the height difference relative to the rope diameter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from core.data.polyline import cumulative_arc_length
from core.perception.centerline import Raster


@dataclass
class OverUnder:
    """Decision at one crossing between strand passes a and b (point indices into the path)."""

    a_over: bool
    confidence: float
    height_a: float
    height_b: float


@njit(cache=True, nogil=True)
def _nearest(A, B):
    """Distance from each point of A (K, D) to the nearest point of B (L, D), float64."""
    out = np.empty(len(A))
    for i in range(len(A)):
        best = np.inf
        for j in range(len(B)):
            d2 = 0.0
            for k in range(A.shape[1]):
                d2 += (A[i, k] - B[j, k]) ** 2
            best = min(best, d2)
        out[i] = np.sqrt(best)
    return out


def _min_dist(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    return _nearest(np.ascontiguousarray(A, np.float64), np.ascontiguousarray(B, np.float64))


def _arc(pts: np.ndarray) -> np.ndarray:
    return cumulative_arc_length(pts)


def _window(pts: np.ndarray, s: np.ndarray, idx: int, reach: float) -> np.ndarray:
    return np.nonzero(np.abs(s - s[idx]) <= reach)[0]


def strand_height(
    raster: Raster,
    pts: np.ndarray,
    s: np.ndarray,
    idx: int,
    other: np.ndarray,
    width: float,
) -> tuple[float, np.ndarray]:
    """Mean top height of a strand near a crossing, outside the other strand's footprint."""
    near = _window(pts, s, idx, 3.0 * width)
    if len(near) == 0 or len(other) == 0:
        return float("nan"), near
    d = _min_dist(pts[near], other)
    outside = near[d > 0.5 * width + 2.0]
    if len(outside) == 0:
        return float("nan"), outside
    h = raster.height_at(pts[outside], radius=1)
    h = h[np.isfinite(h)]
    return (float(np.mean(h)) if len(h) else float("nan")), outside


def decide(
    raster: Raster, pts: np.ndarray, ia: int, ib: int, width: float, diameter: float
) -> OverUnder:
    """Which of the two passes (indices ia, ib into the ordered raster path) is on top."""
    s = _arc(pts)
    wa = _window(pts, s, ia, 4.0 * width)
    wb = _window(pts, s, ib, 4.0 * width)
    ha, _ = strand_height(raster, pts, s, ia, pts[wb], width)
    hb, _ = strand_height(raster, pts, s, ib, pts[wa], width)
    if not (np.isfinite(ha) and np.isfinite(hb)):
        return OverUnder(True, 0.0, ha, hb)
    diff = ha - hb
    conf = float(np.tanh(abs(diff) / max(0.25 * diameter, 1e-4)))
    return OverUnder(bool(diff >= 0), conf, ha, hb)


def hidden_indices(pts: np.ndarray, ib: int, over_pts: np.ndarray, width: float) -> np.ndarray:
    """Indices of the lower strand near index ib that lie under the upper strand's footprint."""
    s = _arc(pts)
    near = _window(pts, s, ib, 4.0 * width)
    if len(near) == 0 or len(over_pts) == 0:
        return near[:0]
    d = _min_dist(pts[near], over_pts)
    return near[d <= 0.75 * width + 3.0]
