"""Ordered polylines (M, D): cumulative arc length, arc-length resampling, and where a
polyline crosses itself seen from above (2D segment intersection).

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


# a rope observed this much shorter or longer than it is was seen in part (a piece dropped, an
# end hidden, a tight knot's strands in contact): nothing starts or re-seeds the twin from it
WHOLE_ROPE_TOLERANCE = 0.1


def length_problem(
    points: np.ndarray, length: float, what: str, tol: float = WHOLE_ROPE_TOLERANCE
) -> str | None:
    """Why the polyline (`what`, e.g. "observed rope") cannot be the whole rope of `length` [m]
    (None when it can): its length is off by more than `tol` of the rope's."""
    seen = float(cumulative_arc_length(points)[-1])
    if abs(seen - length) > tol * length:
        return f"the {what} is {seen:.3f} m long, the rope {length:.3f} m"
    return None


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


def segment_pairs(
    p: np.ndarray, r: np.ndarray, q: np.ndarray, s: np.ndarray, eps: float = 1e-15
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where 2D segments p + t r (A, 2) and q + u s (B, 2) meet, for every pair: (t, u, ok)
    each (A, B); `ok` is False where a pair is parallel (|r x s| <= eps; t, u are then -1)."""
    rxs = r[:, None, 0] * s[None, :, 1] - r[:, None, 1] * s[None, :, 0]
    ok = np.abs(rxs) > eps
    den = np.where(ok, rxs, 1.0)
    qp = q[None, :, :] - p[:, None, :]
    t = np.where(ok, (qp[..., 0] * s[None, :, 1] - qp[..., 1] * s[None, :, 0]) / den, -1.0)
    u = np.where(ok, (qp[..., 0] * r[:, None, 1] - qp[..., 1] * r[:, None, 0]) / den, -1.0)
    return t, u, ok


def within(x: np.ndarray, bounds: str) -> np.ndarray:
    """x in [0, 1] ("closed"), [0, 1) ("half-open") or (0, 1) ("open")."""
    if bounds == "closed":
        return (x >= 0) & (x <= 1)
    if bounds == "half-open":
        return (x >= 0) & (x < 1)
    if bounds == "open":
        return (x > 0) & (x < 1)
    raise ValueError(f"bounds must be closed, half-open or open, got {bounds!r}")


def self_intersections(
    points: np.ndarray,
    min_gap: int = 2,
    bounds: str = "closed",
    eps: float = 1e-15,
    block: int = 256,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Crossings of an ordered polyline seen from above (its x, y): segments i < j with
    j - i >= min_gap that meet at parameters t (along i) and u (along j) within `bounds`.
    Returns (i, j, t, u), ordered by i then j; computed `block` rows at a time."""
    xy = np.asarray(points, dtype=np.float64)[:, :2]
    p, r = xy[:-1], np.diff(xy, axis=0)
    n = len(p)
    out: list[tuple[np.ndarray, ...]] = []
    for lo in range(0, max(n - min_gap, 0), block):
        rows = np.arange(lo, min(lo + block, n - min_gap))
        cols = np.arange(rows[0] + min_gap, n)
        t, u, ok = segment_pairs(p[rows], r[rows], p[cols], r[cols], eps)
        hit = ok & (cols[None, :] - rows[:, None] >= min_gap) & within(t, bounds)
        hit &= within(u, bounds)
        a, b = np.nonzero(hit)
        out.append((rows[a], cols[b], t[a, b], u[a, b]))
    if not out:
        empty = np.zeros(0)
        return empty.astype(np.int64), empty.astype(np.int64), empty, empty
    return tuple(np.concatenate(c) for c in zip(*out, strict=True))  # type: ignore[return-value]
