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


def _cross_from_above(a0, a1, b0, b1) -> np.ndarray:
    """Whether segments a0->a1 and b0->b1 ((K, 3) each) cross seen from above."""

    def orient(p, q, r):
        return (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])

    return (orient(a0, a1, b0) * orient(a0, a1, b1) < 0) & (
        orient(b0, b1, a0) * orient(b0, b1, a1) < 0
    )


def fit_chain(
    points: np.ndarray,
    params: RopeParams,
    n: int,
    clearance: float = 2.1,
    pull_rounds: int = 60,
    final_rounds: int = 80,
) -> np.ndarray:
    """n joint points of a chain of n - 1 straight links of the rope's rest length each, as close
    to the polyline `points` as strands `clearance` radii apart allow, above the table.

    The points the arc-length resampling puts on the polyline are the target; their chords are
    shorter than the links where the rope bends (a tight knot loses up to a quarter of a link
    per joint) and the links of a coarse chain cut through the strand they cross. Position-based
    rounds pull the chain towards the target, restore the link lengths and push strands closer
    than `clearance` apart (the strand on top at a crossing seen from above, read off the
    polyline's heights, is pushed up, the other down, down to the table); the last rounds
    only project (lengths, clearance, table). Which strand is on top is kept, and strands are
    moved only as far as the clearance needs (separate_crossings lifts a tight knot's upper
    strands by up to 4 cm at 34 points; this moves them by millimetres).
    """
    r = params.radius
    zmin = r + 2e-4
    fine = resample_to_rest(points, max(len(points), 4 * n), params.length)
    fine[:, 2] = np.maximum(fine[:, 2], zmin)
    frac = cumulative_arc_length(fine)
    frac /= frac[-1]
    target = resample_to_rest(fine, n, params.length)
    target[:, 2] = np.maximum(target[:, 2], zmin)
    link = params.length / (n - 1)
    x = target.copy()
    m = n - 1
    skip = int(np.ceil(np.pi * r / link)) + 2
    ii, jj = np.triu_indices(m, k=skip)
    want = clearance * r
    up = np.array([0.0, 0.0, 1.0])
    ends = np.zeros(n)
    ends[:-1] += 1.0
    ends[1:] += 1.0
    for k in range(pull_rounds + final_rounds):
        if k < pull_rounds:
            x += 0.2 * (target - x)
        for _ in range(4):  # link lengths (Jacobi, averaged at shared points)
            d = np.diff(x, axis=0)
            length = np.linalg.norm(d, axis=1, keepdims=True)
            corr = 0.5 * (length - link) * d / np.maximum(length, 1e-12)
            dx = np.zeros_like(x)
            dx[:-1] += corr
            dx[1:] -= corr
            x += dx / ends[:, None]
        dist, s, t = segment_distances(x[:-1], x[1:])
        close = dist[ii, jj] < want
        if k >= pull_rounds and not close.any():
            if np.abs(np.linalg.norm(np.diff(x, axis=0), axis=1) - link).max() < 1e-5 * link:
                break
        if close.any():
            a, b = ii[close], jj[close]
            sa, tb = s[a, b], t[a, b]
            pa = x[a] + sa[:, None] * (x[a + 1] - x[a])
            pb = x[b] + tb[:, None] * (x[b + 1] - x[b])
            a_top = np.interp((a + sa) / m, frac, fine[:, 2]) >= np.interp(
                (b + tb) / m, frac, fine[:, 2]
            )
            normal = np.where(a_top[:, None], pa - pb, pb - pa)  # bottom strand -> top strand
            size = np.linalg.norm(normal, axis=1)
            crossing = _cross_from_above(x[a], x[a + 1], x[b], x[b + 1])
            vertical = (size < 1e-9) | (crossing & (normal[:, 2] < 0.5 * size))
            normal = np.where(vertical[:, None], up, normal / np.maximum(size, 1e-12)[:, None])
            push = 0.5 * (want + 0.01 * r - dist[a, b])[:, None] * normal  # a little past
            idx, val = [], []
            for seg, u, sign in (
                (np.where(a_top, a, b), np.where(a_top, sa, tb), 1.0),
                (np.where(a_top, b, a), np.where(a_top, tb, sa), -1.0),
            ):
                norm = np.maximum(u**2 + (1.0 - u) ** 2, 1e-9)
                for off, wgt in ((0, 1.0 - u), (1, u)):
                    idx.append(seg + off)
                    val.append(sign * push * (wgt / norm)[:, None])
            idx = np.concatenate(idx)
            val = np.concatenate(val)
            dx = np.stack([np.bincount(idx, val[:, c], minlength=n) for c in range(3)], axis=1)
            count = np.bincount(idx, minlength=n)
            x += dx / np.maximum(count, 1.0)[:, None]
        x[:, 2] = np.maximum(x[:, 2], zmin)
    return x


def prepare_initial(
    points: np.ndarray, params: RopeParams, n: int | None = None, clearance: float = 2.1
) -> np.ndarray:
    """Perceived points -> simulation start: a chain of rest-length links along them, above the
    table, strands `clearance` radii apart (fit_chain)."""
    pts = validate_particles(points)
    n = len(pts) if n is None else n
    return fit_chain(pts, params, n, clearance)


def segment_frames(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Capsule centres (M,3) and twist-free orientations (M,4 xyzw, local z along the segment)."""
    d = np.diff(points, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    quats = np.empty((len(d), 4))
    quats[0] = Q.from_two_vectors(Q.Z_AXIS, d[0])
    for i in range(1, len(d)):  # parallel transport: minimal rotation from segment to segment
        quats[i] = Q.multiply(Q.from_two_vectors(d[i - 1], d[i]), quats[i - 1])
    return 0.5 * (points[:-1] + points[1:]), quats
