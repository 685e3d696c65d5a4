"""Rope geometry before and around the simulation: rest-length resampling, crossings kept apart,
segment frames, strand distances. Pure numpy (no warp)."""

from __future__ import annotations

import numpy as np

from core.data.polyline import cumulative_arc_length, self_intersections
from core.data.rope_params import RopeParams
from core.sim import quat as Q
from core.sim.validation import validate_particles


def resample_to_rest(points: np.ndarray, n: int, length: float) -> np.ndarray:
    """n points at rest spacing length/(n-1) along the polyline, centred on it.

    A polyline longer than the rope is trimmed equally at both ends, a shorter one is extended
    along its end tangents, so the rope keeps its rest length whatever perception measured.
    """
    pts = validate_particles(points)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
    pts = pts[keep]
    if len(pts) < 2:
        raise ValueError("particles collapse to a single point")
    seglen = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = cumulative_arc_length(pts)
    total = s[-1]
    targets = (total - length) / 2.0 + np.arange(n) * (length / (n - 1))
    out = np.empty((n, 3))
    for k in range(3):
        out[:, k] = np.interp(targets, s, pts[:, k])
    t0 = (pts[1] - pts[0]) / seglen[0]
    t1 = (pts[-1] - pts[-2]) / seglen[-1]
    lo = targets < 0
    hi = targets > total
    out[lo] = pts[0] + targets[lo, None] * t0
    out[hi] = pts[-1] + (targets[hi, None] - total) * t1
    return out


def segment_distances(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All-pairs closest distances between segments a[i]->b[i]; returns (dist, s, t)."""
    d1 = (b - a)[:, None, :]
    d2 = (b - a)[None, :, :]
    r = a[:, None, :] - a[None, :, :]
    aa = np.sum(d1 * d1, -1)
    ee = np.sum(d2 * d2, -1)
    f = np.sum(d2 * r, -1)
    c = np.sum(d1 * r, -1)
    bb = np.sum(d1 * d2, -1)
    denom = aa * ee - bb * bb
    s = np.where(denom > 1e-18, np.clip((bb * f - c * ee) / np.maximum(denom, 1e-18), 0, 1), 0.0)
    t = np.clip((bb * s + f) / np.maximum(ee, 1e-18), 0, 1)
    s = np.clip((bb * t - c) / np.maximum(aa, 1e-18), 0, 1)
    p1 = a[:, None, :] + s[..., None] * d1
    p2 = a[None, :, :] + t[..., None] * d2
    return np.linalg.norm(p1 - p2, axis=-1), s, t


def min_self_distance(points: np.ndarray, radius: float, seg: float | None = None) -> float:
    """Smallest centreline distance between segments that are not neighbours along the rope.

    Pairs closer along the rope than pi * radius (plus two segments) are skipped: a rope cannot
    reach those without folding tighter than its own thickness.
    """
    pts = np.asarray(points, dtype=np.float64)
    return min_segment_distance(pts[:-1], pts[1:], radius, seg)


def min_segment_distance(
    seg_a: np.ndarray, seg_b: np.ndarray, radius: float, seg: float | None = None
) -> float:
    """`min_self_distance` for segments given by their end points a[i] -> b[i] (M, 3) each."""
    seg_a = np.asarray(seg_a, dtype=np.float64)
    seg_b = np.asarray(seg_b, dtype=np.float64)
    if seg is None:
        seg = float(np.mean(np.linalg.norm(seg_b - seg_a, axis=1)))
    d, _, _ = segment_distances(seg_a, seg_b)
    m = len(seg_a)
    skip = int(np.ceil(np.pi * radius / seg)) + 2
    i, j = np.triu_indices(m, k=skip)
    if len(i) == 0:
        return float("inf")
    return float(d[i, j].min())


def crossings(points: np.ndarray) -> list[tuple[int, int, bool]]:
    """Crossings of the rope seen from above: (segment i, segment j > i, i is on top).

    Used to check that settling keeps the topology (same crossings, same strand on top).
    """
    p = np.asarray(points, dtype=np.float64)
    out = []
    for i, j, s, t in zip(*self_intersections(p, min_gap=2, bounds="closed"), strict=True):
        zi = p[i, 2] + s * (p[i + 1, 2] - p[i, 2])
        zj = p[j, 2] + t * (p[j + 1, 2] - p[j, 2])
        out.append((int(i), int(j), bool(zi > zj)))
    return out


def separate_crossings(points: np.ndarray, radius: float, iterations: int = 30) -> np.ndarray:
    """Lift the upper strand at each crossing until strands are >= 2.1 radii apart.

    Which strand is on top comes from the z of the closest points, so the topology given by
    perception (over/under) is kept; the lift is spread smoothly along the upper strand.
    """
    pts = np.array(points, dtype=np.float64)
    n = len(pts)
    seg = float(np.mean(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    skip = int(np.ceil(np.pi * radius / seg)) + 2
    want = 2.1 * radius
    idx = np.arange(n)
    width = max(3.0 * radius / seg, 1.5)
    for _ in range(iterations):
        d, s, t = segment_distances(pts[:-1], pts[1:])
        m = n - 1
        i, j = np.triu_indices(m, k=skip)
        close = d[i, j] < want
        if not np.any(close):
            break
        lift = np.zeros(n)
        for a, b in zip(i[close], j[close], strict=True):
            za = pts[a, 2] + s[a, b] * (pts[a + 1, 2] - pts[a, 2])
            zb = pts[b, 2] + t[a, b] * (pts[b + 1, 2] - pts[b, 2])
            top, u = (a, s[a, b]) if za >= zb else (b, t[a, b])
            deficit = want - d[a, b] + 1e-4
            centre = top + u
            lift = np.maximum(lift, deficit * np.exp(-0.5 * ((idx - centre) / width) ** 2))
        pts[:, 2] += lift
    return pts


def prepare_initial(points: np.ndarray, params: RopeParams, n: int | None = None) -> np.ndarray:
    """Perceived points -> simulation start: rest spacing, above the table, crossings apart."""
    pts = validate_particles(points)
    n = len(pts) if n is None else n
    pts = resample_to_rest(pts, n, params.length)
    pts[:, 2] = np.maximum(pts[:, 2], params.radius + 2e-4)
    return separate_crossings(pts, params.radius)


def segment_frames(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Capsule centres (M,3) and twist-free orientations (M,4 xyzw, local z along the segment)."""
    d = np.diff(points, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    quats = np.empty((len(d), 4))
    quats[0] = Q.from_two_vectors(Q.Z_AXIS, d[0])
    for i in range(1, len(d)):  # parallel transport: minimal rotation from segment to segment
        quats[i] = Q.multiply(Q.from_two_vectors(d[i - 1], d[i]), quats[i - 1])
    return 0.5 * (points[:-1] + points[1:]), quats
