"""Knot diagrams laid out on the table: 3D rope centerlines with real over/under crossings.

Each layout is a planar curve (an opened knot diagram: overhand = opened trefoil, figure-eight
= opened 4_1, a loop with one crossing, an S-curve without crossings) scaled to the rope's
length, placed and rotated on the table, with the upper strand lifted by ~2 radii at every
crossing. `find_crossings` recovers crossings (arc-length fractions, over/under) from any
centerline, so the same code checks a layout before and after physical settling.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.data.polyline import cumulative_arc_length, resample_polyline, self_intersections

KNOT_TYPES = ("overhand", "loop", "figure_eight", "s_curve")
# number of crossings each diagram has by construction
KNOT_CROSSINGS = {"overhand": 3, "loop": 1, "figure_eight": 4, "s_curve": 0}


@dataclass(frozen=True)
class TrueCrossing:
    """A crossing: arc-length fractions of the over and under strand, and its 3D position.

    `position` is the crossing's table-plane point with z midway between the two strands.
    """

    s_over: float
    s_under: float
    position: tuple[float, float, float]
    gap: float = 0.0  # vertical centre distance between the two strands [m]

    def to_dict(self) -> dict[str, Any]:
        return {
            "s_over": float(self.s_over),
            "s_under": float(self.s_under),
            "position": [float(x) for x in self.position],
            "gap": float(self.gap),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrueCrossing:
        return cls(
            float(d["s_over"]),
            float(d["s_under"]),
            tuple(float(x) for x in d["position"]),
            float(d.get("gap", 0.0)),
        )


@dataclass
class KnotLayout:
    """A rope layout: centerline (M,3) ordered end to end, its crossings and how it was made."""

    kind: str
    centerline: np.ndarray
    crossings: list[TrueCrossing]
    radius: float
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def length(self) -> float:
        return float(np.sum(np.linalg.norm(np.diff(self.centerline, axis=0), axis=1)))


def _trefoil(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trefoil knot: xy projection (3 crossings) and height that sets over/under."""
    xy = np.stack([np.sin(t) + 2 * np.sin(2 * t), np.cos(t) - 2 * np.cos(2 * t)], 1)
    return xy, -np.sin(3 * t)


def _figure_eight(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Figure-eight knot 4_1: xy projection (4 crossings) and height that sets over/under."""
    r = 2 + np.cos(2 * t)
    return np.stack([r * np.cos(3 * t), r * np.sin(3 * t)], 1), np.sin(4 * t)


def _apex(fn, n: int = 4000) -> float:
    """Parameter of the point farthest from the origin (an outer lobe on the convex hull)."""
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    xy, _ = fn(t)
    return float(t[np.argmax(np.linalg.norm(xy, axis=1))])


def _opened_knot(fn, gap: float, n: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """Cut a closed knot diagram open at an outer apex, leaving a parameter gap between ends."""
    t0 = _apex(fn)
    t = t0 + gap / 2 + np.linspace(0.0, 2 * np.pi - gap, n)
    return fn(t)


def _with_tails(
    xy: np.ndarray,
    height: np.ndarray,
    tail_len: tuple[float, float],
    bend: tuple[float, float],
    outward: bool = False,
    n_tail: int = 80,
) -> tuple[np.ndarray, np.ndarray]:
    """Extend both ends by `tail_len`, curving gently by `bend` rad/m.

    With `outward` (an opened knot, whose two ends face each other across the cut) each tail
    turns smoothly from its tangent to point away from the knot, the two tails diverging.
    """
    centre = xy.mean(axis=0)
    mid = 0.5 * (xy[0] + xy[-1])
    u = mid - centre
    u_ang = np.arctan2(u[1], u[0])
    pieces_xy, pieces_h = [], []
    for end, L, k in ((0, tail_len[0], bend[0]), (1, tail_len[1], bend[1])):
        p, q = (xy[0], xy[3]) if end == 0 else (xy[-1], xy[-4])
        d = p - q
        ang0 = np.arctan2(d[1], d[0])
        s = np.linspace(0.0, L, n_tail + 1)[1:]
        if outward:
            # target: outward, spread 35 deg to this end's side of the cut
            w = p - mid
            side = np.sign(u[0] * w[1] - u[1] * w[0]) or (1.0 if end == 0 else -1.0)
            target = u_ang + side * np.radians(35.0)
            diff = (ang0 - target + np.pi) % (2 * np.pi) - np.pi
            ang = target + diff * np.exp(-s / 0.015) + k * s
        else:
            ang = ang0 + k * s
        ds = L / n_tail
        tail = p + np.cumsum(np.stack([np.cos(ang), np.sin(ang)], 1) * ds, axis=0)
        h = np.zeros(len(tail))
        if end == 0:
            pieces_xy.insert(0, tail[::-1])
            pieces_h.insert(0, h)
        else:
            pieces_xy.append(tail)
            pieces_h.append(h)
    return (
        np.vstack([pieces_xy[0], xy, pieces_xy[1]]),
        np.concatenate([pieces_h[0], height, pieces_h[1]]),
    )


def _base_curve(kind: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Unit-size diagram of `kind` without tails: xy (M,2) and a height that orders crossings."""
    if kind == "overhand":
        return _opened_knot(_trefoil, gap=rng.uniform(0.35, 0.6))
    if kind == "figure_eight":
        return _opened_knot(_figure_eight, gap=rng.uniform(0.25, 0.4))
    if kind == "loop":
        # alpha curve x = t^2 - 1, y = t (t^2 - 1): one self-crossing at t = +-1
        T = rng.uniform(1.1, 1.3)
        t = np.linspace(-T, T, 400)
        xy = np.stack([t**2 - 1, t * (t**2 - 1)], 1)
        sign = 1.0 if rng.random() < 0.5 else -1.0
        return xy, sign * t
    if kind == "s_curve":
        periods = rng.uniform(0.9, 1.6)
        t = np.linspace(0.0, 1.0, 400)
        amp = rng.uniform(0.10, 0.22)
        xy = np.stack([t, amp * np.sin(2 * np.pi * periods * t)], 1)
        return xy, np.zeros(len(t))
    raise ValueError(f"unknown knot kind {kind!r}; expected one of {KNOT_TYPES}")


# ---------------------------------------------------------------- crossings


def _segment_intersections(xy: np.ndarray, skip: int = 2):
    """All proper intersections between segments of a 2D polyline more than `skip` apart:
    (i, j, a, b) with i < j and parameters a, b in [0, 1) along them."""
    hits = self_intersections(xy, min_gap=skip + 1, bounds="half-open")
    return [(int(i), int(j), float(a), float(b)) for i, j, a, b in zip(*hits, strict=True)]


def find_crossings(centerline: np.ndarray, min_separation: float = 0.0) -> list[TrueCrossing]:
    """Crossings of a centerline seen from above, sorted by the over strand's arc length.

    The strand with the higher centre at the crossing point is "over". Intersections closer
    than `min_separation` (in arc-length fraction on both strands) are merged as one.
    """
    pts = np.asarray(centerline, dtype=np.float64)
    s = cumulative_arc_length(pts)
    total = s[-1]
    found = []
    for i, j, a, b in _segment_intersections(pts[:, :2]):
        pi = pts[i] + a * (pts[i + 1] - pts[i])
        pj = pts[j] + b * (pts[j + 1] - pts[j])
        si = (s[i] + a * (s[i + 1] - s[i])) / total
        sj = (s[j] + b * (s[j + 1] - s[j])) / total
        over_i = pi[2] >= pj[2]
        s_over, s_under = (si, sj) if over_i else (sj, si)
        pos = (float(pi[0]), float(pi[1]), float(0.5 * (pi[2] + pj[2])))
        found.append(TrueCrossing(s_over, s_under, pos, float(abs(pi[2] - pj[2]))))
    merged: list[TrueCrossing] = []
    for c in found:
        if any(
            abs(c.s_over - m.s_over) < min_separation
            and abs(c.s_under - m.s_under) < min_separation
            for m in merged
        ):
            continue
        merged.append(c)
    return sorted(merged, key=lambda c: c.s_over)


def gauss_code(crossings: list[TrueCrossing]) -> list[tuple[int, str]]:
    """Sequence of (crossing index, 'O'|'U') met walking the rope from s = 0 to 1."""
    events = []
    for k, c in enumerate(crossings):
        events.append((c.s_over, k, "O"))
        events.append((c.s_under, k, "U"))
    events.sort()
    # renumber crossings by first appearance so codes of equal knots compare equal
    order: dict[int, int] = {}
    code = []
    for _, k, ou in events:
        order.setdefault(k, len(order))
        code.append((order[k], ou))
    return code


def same_topology(a: list[TrueCrossing], b: list[TrueCrossing], tol: float = 0.08) -> bool:
    """True when two crossing lists have the same Gauss code and each crossing moved < `tol`."""
    if len(a) != len(b) or gauss_code(a) != gauss_code(b):
        return False
    for ca in a:
        if not any(
            abs(ca.s_over - cb.s_over) < tol and abs(ca.s_under - cb.s_under) < tol for cb in b
        ):
            return False
    return True


def is_alternating(crossings: list[TrueCrossing]) -> bool:
    """Over and under alternate along the rope (true for the minimal overhand/figure-eight)."""
    code = [ou for _, ou in gauss_code(crossings)]
    return all(code[k] != code[k + 1] for k in range(len(code) - 1))


# ---------------------------------------------------------------- layouts


def _min_clearance(xy: np.ndarray, s: np.ndarray, crossings_xy: np.ndarray, near: float) -> float:
    """Smallest 2D distance between points far apart along the rope and away from crossings."""
    d = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=2)
    far = np.abs(s[:, None] - s[None, :]) > near
    if len(crossings_xy):
        dc = np.min(np.linalg.norm(xy[:, None, :] - crossings_xy[None], axis=2), axis=1)
        away = dc > near
        far &= away[:, None] & away[None, :]
    return float(d[far].min()) if np.any(far) else np.inf


def make_layout(
    kind: str,
    length: float,
    radius: float,
    rng: np.random.Generator,
    n_points: int = 300,
    workspace: float = 0.08,
    max_tries: int = 40,
    bounds: tuple[float, float] = (0.5, 0.36),
) -> KnotLayout:
    """A random layout of `kind` for a rope of `length` and `radius` on the table (z = 0).

    Size, tail lengths, tail curvature, position (within +-`workspace` m), rotation and mirror
    image are random; the upper strand is lifted by ~2 radii around each crossing. The result
    is checked: the intended number of crossings, strands apart elsewhere, over/under as
    designed (alternating for the knots), and the whole rope within +-`bounds` (x, y) metres.
    """
    if kind not in KNOT_TYPES:
        raise ValueError(f"unknown knot kind {kind!r}; expected one of {KNOT_TYPES}")
    if length <= 0 or radius <= 0:
        raise ValueError(f"make_layout: length and radius must be positive ({length}, {radius})")
    for _ in range(max_tries):
        xy, h = _base_curve(kind, rng)
        xy = xy - xy.mean(axis=0)
        knot_len = cumulative_arc_length(xy)[-1]
        # knot part takes 40-60% of the rope (the rest are tails to grasp and pull)
        frac = {"overhand": (0.45, 0.6), "figure_eight": (0.55, 0.7), "loop": (0.3, 0.45)}.get(
            kind, (0.9, 1.0)
        )
        scale = rng.uniform(*frac) * length / knot_len
        xy = xy * scale
        rest = length - cumulative_arc_length(xy)[-1]
        if kind == "s_curve":
            tails = (rest / 2, rest / 2)
        else:
            split = rng.uniform(0.35, 0.65)
            tails = (rest * split, rest * (1 - split))
        bend = tuple(rng.uniform(-1.5, 1.5, 2))
        xy, h = _with_tails(xy, h, tails, bend, outward=kind in ("overhand", "figure_eight"))
        # random mirror, rotation and placement
        if rng.random() < 0.5:
            xy[:, 1] = -xy[:, 1]
            h = -h  # mirror image of a knot: flip over/under as well to stay a real knot
        ang = rng.uniform(0, 2 * np.pi)
        R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        xy = xy @ R.T
        xy = xy - 0.5 * (xy.min(0) + xy.max(0)) + rng.uniform(-workspace, workspace, 2)
        if np.any(np.abs(xy) > np.asarray(bounds)):  # keep the rope on the table
            continue
        flat = np.column_stack([xy, np.full(len(xy), radius)])
        # arc-length resample (the crossing-order height rides along, not part of the length)
        s_old = cumulative_arc_length(flat)
        flat = resample_polyline(flat, n_points)
        h = np.interp(cumulative_arc_length(flat), s_old, h)
        layout = _lift_crossings(kind, flat, h, radius)
        if layout is None:
            continue
        layout.params = {
            "kind": kind,
            "scale": float(scale),
            "rotation": float(ang),
            "tails": [float(t) for t in tails],
            "bend": [float(b) for b in bend],
        }
        return layout
    raise RuntimeError(f"make_layout: could not make a valid {kind!r} layout in {max_tries} tries")


def _lift_crossings(kind: str, flat: np.ndarray, h: np.ndarray, radius: float) -> KnotLayout | None:
    """Raise the upper strand at each 2D crossing by 2 radii (smooth bump); None if invalid."""
    s = cumulative_arc_length(flat)
    raw = []
    for i, j, a, b in _segment_intersections(flat[:, :2]):
        hi = h[i] + a * (h[i + 1] - h[i])
        hj = h[j] + b * (h[j + 1] - h[j])
        si = s[i] + a * (s[i + 1] - s[i])
        sj = s[j] + b * (s[j + 1] - s[j])
        raw.append((si, sj, hi >= hj, flat[i, :2] + a * (flat[i + 1, :2] - flat[i, :2])))
    if len(raw) != KNOT_CROSSINGS[kind]:
        return None
    # the knot's crossings must not sit on one another (a rope can be grasped between them)
    cxy = np.array([r[3] for r in raw]).reshape(-1, 2)
    if len(cxy) > 1:
        dc = np.linalg.norm(cxy[:, None] - cxy[None], axis=2) + np.eye(len(cxy))
        if dc.min() < 5 * radius:
            return None
    if _min_clearance(flat[:, :2], s, cxy, near=6 * radius) < 3.0 * radius:
        return None
    z = flat[:, 2].copy()
    width = 3.0 * radius  # bump sigma along the over strand
    for si, sj, i_over, _ in raw:
        s_top = si if i_over else sj
        z += 2.0 * radius * np.exp(-0.5 * ((s - s_top) / width) ** 2)
    centerline = np.column_stack([flat[:, :2], z])
    crossings = find_crossings(centerline)
    if len(crossings) != KNOT_CROSSINGS[kind]:
        return None
    if kind in ("overhand", "figure_eight") and not is_alternating(crossings):
        return None
    if any(c.gap < 1.5 * radius for c in crossings):
        return None
    return KnotLayout(kind, centerline, crossings, radius)


def random_layout(
    length: float,
    radius: float,
    rng: np.random.Generator,
    kinds: tuple[str, ...] = KNOT_TYPES,
    **kw,
) -> KnotLayout:
    """A layout of a kind drawn uniformly from `kinds`."""
    kind = kinds[int(rng.integers(len(kinds)))]
    return make_layout(kind, length, radius, rng, **kw)
