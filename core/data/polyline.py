"""Ordered polylines (M, D): cumulative arc length and arc-length resampling.

The one home of this geometry: perception resamples skeletons to particles with it, the sim
resamples to rest spacing, corrections and the synthetic generator resample knots. Inputs keep
their dtype (float32 playback frames stay float32 until np.interp), so results are exactly
what each former copy computed.
"""

from __future__ import annotations

import numpy as np


def cumulative_arc_length(points: np.ndarray) -> np.ndarray:
    """Arc length (M,) at each point of an ordered polyline (M, D), starting at 0 ([0.0] when
    the polyline is empty)."""
    pts = np.asarray(points)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def arc_fraction(points: np.ndarray) -> np.ndarray:
    """Arc length of every point as a fraction of the total, in [0, 1] (zeros if no length)."""
    s = cumulative_arc_length(points)
    total = s[-1]
    return s / total if total > 0 else np.zeros_like(s)


def points_at(points: np.ndarray, targets: np.ndarray | float, s: np.ndarray | None = None):
    """Points of the polyline at arc lengths `targets` (clamped to the ends): (K, D) or (D,).

    `s` is the polyline's cumulative arc length when the caller already has it.
    """
    pts = np.asarray(points)
    s = cumulative_arc_length(pts) if s is None else s
    return np.stack([np.interp(targets, s, pts[:, k]) for k in range(pts.shape[1])], axis=-1)


def resample_polyline(points: np.ndarray, n: int) -> np.ndarray:
    """`n` points evenly spaced in arc length along an ordered polyline (M, D), ends kept.

    Index i of the result is always the fraction i / (n - 1) of the polyline's length.
    Zero-length segments are skipped; ValueError for fewer than 2 points, n < 2 or no length.
    """
    pts = np.asarray(points)
    if not np.issubdtype(pts.dtype, np.floating):
        pts = pts.astype(np.float64)
    if pts.ndim != 2 or len(pts) < 2:
        raise ValueError(f"resample needs an (M, D) polyline with M >= 2, got shape {pts.shape}")
    if n < 2:
        raise ValueError(f"resample needs n >= 2, got {n}")
    s = cumulative_arc_length(pts)
    if s[-1] <= 0:
        raise ValueError("resample got a polyline of zero length")
    keep = np.concatenate([[True], np.diff(s) > 0])
    s, pts = s[keep], pts[keep]
    return points_at(pts, np.linspace(0.0, s[-1], n), s)
