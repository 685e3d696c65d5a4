"""Rope masks with ground truth for the 2D tracer: the case classes where tracing is hard.

Each case is one or more ropes drawn top-down as (M, 3) centerlines in pixels (x, y, centre
height z), width w (= 2 radii): crossings swept from 10 to 90 degrees, loops closing at a
crossing, strands in contact along a stretch, and 1-4 ropes in one image. Layouts are made to be
physically plausible: bends no tighter than about one rope width, ropes apart except where they
cross or touch, and where one strand lies on another its centre rides at least one diameter above
the lower centre (draped, smoothed), so over/under and depth are real. Everything is seeded.

`case_set(seed)` is the benchmark set; `TraceCase.mask()`, `.instances()`, `.depth()` render it,
`.crossings()` lists the true crossings with their angle and which strand is on top.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

CLASSES = ("crossing", "loop", "contact", "multi")
ANGLES = (10, 15, 20, 30, 45, 60, 75, 90)
WIDTHS = (8, 16, 24, 40)
SHAPE = (672, 896)  # (H, W): the masks of the real-photo comparison


@dataclass
class TraceCase:
    """One mask case: ropes (list of (M, 3) pixel centerlines x, y, z) of width `width` px."""

    name: str
    kind: str
    width: float
    ropes: list[np.ndarray]
    shape: tuple[int, int] = SHAPE
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def radius(self) -> float:
        return 0.5 * self.width

    def instances(self) -> list[np.ndarray]:
        """One boolean (H, W) footprint per rope, as seen from straight above."""
        return [_draw(self.shape, r[:, :2], self.width) for r in self.ropes]

    def mask(self) -> np.ndarray:
        """The union of all footprints, uint8 0/255 (what a segmenter would give)."""
        out = np.zeros(self.shape, bool)
        for m in self.instances():
            out |= m
        return out.astype(np.uint8) * 255

    def depth(self, camera_height: float | None = None) -> np.ndarray:
        """Depth (px units) seen by an orthographic camera `camera_height` above the table:
        camera_height - top surface height; the table where no rope is."""
        from scipy.spatial import cKDTree

        ch = camera_height if camera_height is not None else 20.0 * self.width
        top = np.zeros(self.shape)
        r = self.radius
        yy, xx = np.nonzero(self.mask())
        px = np.column_stack([xx, yy]).astype(float)
        for rope in self.ropes:
            dense = _densify(rope, 0.5)
            tree = cKDTree(dense[:, :2])
            k = min(len(dense), int(4 * r) + 8)
            d, i = tree.query(px, k=k, distance_upper_bound=r)
            ok = np.isfinite(d)
            zc = np.where(ok, dense[np.minimum(i, len(dense) - 1), 2], -np.inf)
            h = np.where(ok, zc + np.sqrt(np.maximum(r * r - np.where(ok, d, 0) ** 2, 0)), 0)
            top[yy, xx] = np.maximum(top[yy, xx], h.max(axis=1))
        return ch - top

    def crossings(self) -> list[dict[str, Any]]:
        """True crossings: ropes and arc-length fractions of both strands, angle (deg), and
        which is on top ("a" = the first strand listed)."""
        return crossings_of(self.ropes)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "width": self.width,
            "shape": list(self.shape),
            "params": self.params,
            "ropes": [np.round(r, 3).tolist() for r in self.ropes],
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TraceCase:
        return cls(
            d["name"],
            d["kind"],
            float(d["width"]),
            [np.asarray(r, float) for r in d["ropes"]],
            tuple(d["shape"]),
            dict(d.get("params", {})),
        )


# ---------------------------------------------------------------- geometry


def _draw(shape: tuple[int, int], xy: np.ndarray, width: float) -> np.ndarray:
    """Footprint of a rope: every pixel within width / 2 of the centerline (round caps)."""
    import cv2

    m = np.zeros(shape, np.uint8)
    pts = np.round(np.asarray(xy) * 16).astype(np.int32)
    cv2.polylines(m, [pts], False, 1, int(round(width)), lineType=cv2.LINE_8, shift=4)
    return m > 0


def _arc(p: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))])


def _densify(p: np.ndarray, step: float = 1.0) -> np.ndarray:
    s = _arc(p)
    t = np.arange(0.0, s[-1] + 1e-9, step)
    return np.stack([np.interp(t, s, p[:, k]) for k in range(p.shape[1])], axis=1)


def _curve(start: np.ndarray, heading: float, curvature: np.ndarray, step: float) -> np.ndarray:
    """Integrate a heading from a curvature profile (1/px per step) into (M, 2) points."""
    ang = heading + np.concatenate([[0.0], np.cumsum(curvature[:-1] * step)])
    d = np.column_stack([np.cos(ang), np.sin(ang)]) * step
    return start + np.concatenate([[np.zeros(2)], np.cumsum(d[:-1], axis=0)])


def _smooth_curvature(
    rng: np.random.Generator, n: int, step: float, kmax: float, scale: float
) -> np.ndarray:
    """A smooth random curvature profile of n samples, |k| <= kmax, varying over `scale` px."""
    s = np.arange(n) * step
    k = np.zeros(n)
    for _ in range(3):
        lam = rng.uniform(1.0, 3.0) * scale
        k += rng.normal(0, 1) * np.sin(2 * np.pi * s / lam + rng.uniform(0, 2 * np.pi))
    return np.clip(k / 3.0 * kmax * 1.5, -kmax, kmax)


def _strand_through(
    rng: np.random.Generator, c: np.ndarray, heading: float, before: float, after: float, w: float
) -> np.ndarray:
    """A gently bending strand passing point c with `heading`, `before` / `after` px long."""
    kmax = 1.0 / (10.0 * w)
    fw = _curve(c, heading, _smooth_curvature(rng, int(after) + 1, 1.0, kmax, 6 * w), 1.0)
    bw = _curve(c, heading + np.pi, _smooth_curvature(rng, int(before) + 1, 1.0, kmax, 6 * w), 1.0)
    # near the crossing keep it straight (within ~2 widths the angle is the designed one)
    return np.concatenate([bw[::-1], fw[1:]])


def _place(ropes: list[np.ndarray], shape: tuple[int, int], rng, margin: float) -> list | None:
    """Rotate the layout randomly and move it to a random place inside the image, or None."""
    ang = rng.uniform(0, 2 * np.pi)
    R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    xy = [r @ R.T for r in ropes]
    allp = np.concatenate(xy)
    lo, hi = allp.min(0), allp.max(0)
    H, W = shape
    room = np.array([W, H]) - 2 * margin - (hi - lo)
    if np.any(room < 0):
        return None
    off = margin - lo + rng.uniform(0, 1, 2) * room
    return [p + off for p in xy]


def _lift(ropes: list[np.ndarray], w: float, zones: list[np.ndarray], rng) -> list[np.ndarray]:
    """Add centre heights: every rope rests at z = r; where two strands come closer than one
    diameter, the one on top (drawn at random per zone: the designed crossing or contact nearest
    to them) rides on the lower one, z = r + sqrt(4 r^2 - d^2); the profile is then smoothed
    (a rope drapes). Pairs of points closer than 3 widths along one rope are neighbours."""
    from scipy import ndimage
    from scipy.spatial import cKDTree

    r = 0.5 * w
    z = [np.full(len(p), r) for p in ropes]
    owner = np.concatenate([np.full(len(p), k) for k, p in enumerate(ropes)])
    local = np.concatenate([np.arange(len(p)) for p in ropes])
    arc = np.concatenate([_arc(p) for p in ropes])
    allp = np.concatenate([p[:, :2] for p in ropes])
    pairs = cKDTree(allp).query_pairs(2 * r - 1e-6, output_type="ndarray")
    zones = np.asarray(zones, float).reshape(-1, 2)
    if len(pairs) and len(zones):
        i, j = pairs[:, 0], pairs[:, 1]
        far = (owner[i] != owner[j]) | (np.abs(arc[i] - arc[j]) > 3 * w)
        i, j = i[far], j[far]
        mid = 0.5 * (allp[i] + allp[j])
        zone = np.argmin(np.linalg.norm(mid[:, None] - zones[None], axis=2), axis=1)
        first_up = rng.random(len(zones)) < 0.5
        up = np.where(first_up[zone], np.minimum(i, j), np.maximum(i, j))
        lo = np.where(first_up[zone], np.maximum(i, j), np.minimum(i, j))
        d = np.linalg.norm(allp[up] - allp[lo], axis=1)
        ride = r + np.sqrt(np.maximum((2 * r) ** 2 - d**2, 0.0))
        for k in range(len(ropes)):
            sel = owner[up] == k
            np.maximum.at(z[k], local[up][sel], ride[sel])
    out = []
    for p, zz in zip(ropes, z, strict=True):
        sm = ndimage.gaussian_filter1d(zz, 0.75 * w, mode="nearest")
        zz = np.maximum(zz, sm)
        zz = ndimage.gaussian_filter1d(zz, 0.15 * w, mode="nearest")
        out.append(np.column_stack([p[:, :2], zz]))
    return out


def _segments_cross(a: np.ndarray, b: np.ndarray, same: bool, skip: int = 3):
    """(i, j, t, u): proper intersections of polyline a's segment i with b's segment j
    (candidate pairs from a KD-tree on segment midpoints)."""
    from scipy.spatial import cKDTree

    p, r = a[:-1, :2], np.diff(a[:, :2], axis=0)
    q, s = b[:-1, :2], np.diff(b[:, :2], axis=0)
    reach = float(max(np.linalg.norm(r, axis=1).max(), np.linalg.norm(s, axis=1).max()))
    found = cKDTree(p + 0.5 * r).query_ball_tree(cKDTree(q + 0.5 * s), reach)
    ii = np.repeat(np.arange(len(p)), [len(f) for f in found])
    jj = np.fromiter((j for f in found for j in f), int, count=len(ii))
    if same:
        keep = jj > ii + skip
        ii, jj = ii[keep], jj[keep]
    rxs = r[ii, 0] * s[jj, 1] - r[ii, 1] * s[jj, 0]
    qp = q[jj] - p[ii]
    ok = np.abs(rxs) > 1e-12
    ii, jj, rxs, qp = ii[ok], jj[ok], rxs[ok], qp[ok]
    t = (qp[:, 0] * s[jj, 1] - qp[:, 1] * s[jj, 0]) / rxs
    u = (qp[:, 0] * r[ii, 1] - qp[:, 1] * r[ii, 0]) / rxs
    hit = (t >= 0) & (t < 1) & (u >= 0) & (u < 1)
    cols = (ii[hit].tolist(), jj[hit].tolist(), t[hit].tolist(), u[hit].tolist())
    return list(zip(*cols, strict=True))


def crossings_of(ropes: list[np.ndarray]) -> list[dict[str, Any]]:
    """Every 2D crossing between (or within) ropes: rope ids, arc fractions, angle, upper."""
    out = []
    for ia in range(len(ropes)):
        for ib in range(ia, len(ropes)):
            a, b = ropes[ia], ropes[ib]
            sa, sb = _arc(a), _arc(b)
            for i, j, t, u in _segments_cross(a, b, ia == ib):
                pa = a[i] + t * (a[i + 1] - a[i])
                pb = b[j] + u * (b[j + 1] - b[j])
                da, db = a[i + 1, :2] - a[i, :2], b[j + 1, :2] - b[j, :2]
                cos = abs(da @ db) / (np.linalg.norm(da) * np.linalg.norm(db) + 1e-12)
                out.append(
                    {
                        "rope_a": ia,
                        "rope_b": ib,
                        "s_a": float((sa[i] + t * (sa[i + 1] - sa[i])) / sa[-1]),
                        "s_b": float((sb[j] + u * (sb[j + 1] - sb[j])) / sb[-1]),
                        "xy": [float(pa[0]), float(pa[1])],
                        "angle_deg": float(np.degrees(np.arccos(np.clip(cos, 0, 1)))),
                        "upper": "a" if pa[2] >= pb[2] else "b",
                    }
                )
    return out


def _clear(ropes: list[np.ndarray], w: float, allowed: list, reach: float) -> bool:
    """Strands are more than 1.3 widths apart except within `reach` px of the allowed points
    (designed crossings and contacts) and along the same rope (within 3 widths of arc); rope
    ends are 1.5 widths clear of every other strand."""
    from scipy.spatial import cKDTree

    dense = [_densify(r[:, :2], 2.0) for r in ropes]
    owner = np.concatenate([np.full(len(d), k) for k, d in enumerate(dense)])
    arc = np.concatenate([_arc(d) for d in dense])
    allp = np.concatenate(dense)
    tree = cKDTree(allp)
    # every rope end lies apart from all other strands (both footprints part before the ends)
    for k, d in enumerate(dense):
        for end, s_end in ((d[0], 0.0), (d[-1], _arc(d)[-1])):
            near = np.asarray(tree.query_ball_point(end, 1.5 * w), int)
            if np.any((owner[near] != k) | (np.abs(arc[near] - s_end) > 3.0 * w)):
                return False
    pairs = tree.query_pairs(1.3 * w, output_type="ndarray")
    if len(pairs) == 0:
        return True
    i, j = pairs[:, 0], pairs[:, 1]
    far = (owner[i] != owner[j]) | (np.abs(arc[i] - arc[j]) > 3.0 * w)
    if not far.any():
        return True
    mid = 0.5 * (allp[i[far]] + allp[j[far]])
    al = np.asarray(allowed, float).reshape(-1, 2)
    if len(al) == 0:
        return False
    return bool(np.all(np.min(np.linalg.norm(mid[:, None] - al[None], axis=2), axis=1) <= reach))


# ---------------------------------------------------------------- the case classes


def crossing_case(rng, angle: float, w: float, name: str, shape=SHAPE) -> TraceCase:
    """Two ropes crossing once at `angle` degrees."""
    th = np.radians(angle)
    blob = w / np.sin(0.5 * th)  # length of the merged footprint along the bisector
    for _ in range(200):
        c = np.zeros(2)
        span = min(shape) * rng.uniform(0.35, 0.5)
        # each strand runs on 4+ widths past the point where the two footprints part
        lens = [max(span * rng.uniform(0.8, 1.1), 0.5 * blob + 4 * w) for _ in range(4)]
        a = _strand_through(rng, c, 0.0, lens[0], lens[1], w)
        b = _strand_through(rng, c, th, lens[2], lens[3], w)
        ropes = _place([a, b], shape, rng, 1.5 * w)
        if ropes is None:
            continue
        cr = crossings_of([np.column_stack([r, np.zeros(len(r))]) for r in ropes])
        if len(cr) != 1 or not _clear(ropes, w, [cr[0]["xy"]], blob):
            continue
        ropes = _lift(ropes, w, [cr[0]["xy"]], rng)
        if len(crossings_of(ropes)) != 1:
            continue
        return TraceCase(name, "crossing", w, ropes, shape, {"angle": angle})
    raise RuntimeError(f"crossing_case: no layout for angle {angle}, width {w}")


def _teardrop(th: float, D: float, R: float, w: float) -> np.ndarray:
    """A loop from its crossing at the origin: out along +th/2, round a circle of radius R and
    back along -th/2 (the loop's pointed end has opening angle th)."""
    h = 0.5 * th
    t = D * np.cos(h)  # distance from the crossing to the tangent points
    leg = np.linspace(0, t, max(int(t), 2))
    l1 = np.column_stack([leg * np.cos(h), leg * np.sin(h)])
    centre = np.array([D, 0.0])
    # the arc from the upper tangent point round the far side to the lower one (clockwise)
    a = np.linspace(np.pi / 2 + h, -(np.pi / 2 + h), max(int(R * (np.pi + th)), 8))
    arc = centre + R * np.column_stack([np.cos(a), np.sin(a)])
    l2 = np.column_stack([leg[::-1] * np.cos(h), -leg[::-1] * np.sin(h)])
    return np.concatenate([l1, arc[1:-1], l2])


def loop_case(rng, angle: float, w: float, name: str, shape=SHAPE) -> TraceCase:
    """One rope with a loop whose two passes cross at `angle` degrees (a teardrop)."""
    th = np.radians(angle)
    for _ in range(300):
        # the tails run on 2.5+ widths past the point where the two footprints part; the loop
        # shrinks (down to a bend radius of 0.75 widths) until the whole rope fits the image
        tail_min = 0.5 * w / np.sin(0.5 * th) + 2.5 * w
        tail = max(min(shape) * rng.uniform(0.25, 0.45), tail_min)
        room = 0.95 * max(shape) - tail_min - 3 * w
        R = min(rng.uniform(1.2, 3.0) * w, max(room / (1 + 1 / np.sin(0.5 * th)), 0.75 * w))
        D = R / np.sin(0.5 * th)
        loop = _teardrop(th, D, R, w)
        kmax = 1.0 / (10.0 * w)
        # tails continue the loop's legs straight through the crossing, then bend gently
        h = 0.5 * th
        k_in, k_out = (_smooth_curvature(rng, int(tail), 1.0, kmax, 6 * w) for _ in range(2))
        t_in = _curve(np.zeros(2), np.pi + h, k_in, 1.0)
        t_out = _curve(np.zeros(2), np.pi - h, k_out, 1.0)
        rope = np.concatenate([t_in[::-1], loop[1:-1], t_out])
        placed = _place([rope], shape, rng, 1.5 * w)
        if placed is None:
            continue
        rope = placed[0]
        c = rope[len(t_in) - 1]
        if not _clear([rope], w, [c], w / np.sin(0.5 * th)):
            continue
        (full,) = _lift([rope], w, [c], rng)
        if len(crossings_of([full])) != 1:
            continue
        return TraceCase(name, "loop", w, [full], shape, {"angle": angle, "R": R / w})
    raise RuntimeError(f"loop_case: no layout for angle {angle}, width {w}")


def contact_case(rng, variant: str, w: float, name: str, shape=SHAPE) -> TraceCase:
    """Strands in contact along a stretch of 3-10 widths, centre distance 0.8-1.0 widths:
    "pair" = two ropes that meet, run side by side and part; "racket" = one rope folded back on
    itself, a round loop at the fold and the two legs touching along the stretch."""
    for _ in range(300):
        L = rng.uniform(3, 10) * w
        d = rng.uniform(0.8, 1.0) * w
        part = np.radians(rng.uniform(25, 60))
        tail = min(shape) * rng.uniform(0.2, 0.35)
        kmax = 1.0 / (10.0 * w)
        s = np.arange(0, L + 1)
        if variant == "pair":
            legs = []
            for side in (1, -1):
                mid = np.column_stack([s - 0.5 * L, np.full(len(s), side * 0.5 * d)])
                ka = _smooth_curvature(rng, int(tail), 1.0, kmax, 6 * w)
                kb = _smooth_curvature(rng, int(tail), 1.0, kmax, 6 * w)
                ka[: int(2 * w)] = kb[: int(2 * w)] = 0
                a = _curve(mid[-1], side * part, ka, 1.0)
                b = _curve(mid[0], np.pi - side * part, kb, 1.0)
                legs.append(np.concatenate([b[::-1], mid[1:-1], a]))
            pieces = legs
        else:
            R = rng.uniform(1.0, 2.5) * w
            # the fold: a circle of radius R touching both legs' ends (legs at +-d/2)
            a0 = np.arcsin(min(0.5 * d / R, 1.0))
            cx = 0.5 * L + R * np.cos(a0)
            a = np.linspace(np.pi - a0, -(np.pi - a0), max(int(2 * np.pi * R), 16))
            head = np.column_stack([cx + R * np.cos(a), R * np.sin(a)])
            up = np.column_stack([s - 0.5 * L, np.full(len(s), 0.5 * d)])
            lo = np.column_stack([s[::-1] - 0.5 * L, np.full(len(s), -0.5 * d)])
            ka = _smooth_curvature(rng, int(tail), 1.0, kmax, 6 * w)
            kb = _smooth_curvature(rng, int(tail), 1.0, kmax, 6 * w)
            ka[: int(2 * w)] = kb[: int(2 * w)] = 0
            t_up = _curve(up[0], np.pi - part, ka, 1.0)
            t_lo = _curve(lo[-1], np.pi + part, kb, 1.0)
            rope = np.concatenate([t_up[::-1], up[1:], head[1:-1], lo[:-1], t_lo])
            pieces = [rope]
        placed = _place(pieces, shape, rng, 1.5 * w)
        if placed is None:
            continue
        if variant == "pair":
            centre = 0.5 * (placed[0][len(placed[0]) // 2] + placed[1][len(placed[1]) // 2])
        else:
            legs = placed[0][len(t_up) + len(up) // 2], placed[0][-len(t_lo) - len(lo) // 2]
            centre = 0.5 * (legs[0] + legs[1])
        if not _clear(placed, w, [centre], 0.5 * L + 2.5 * w):
            continue
        ropes = _lift(placed, w, [centre], rng)
        if crossings_of(ropes):
            continue
        params = {"variant": variant, "stretch": L / w, "distance": d / w}
        return TraceCase(name, "contact", w, ropes, shape, params)
    raise RuntimeError(f"contact_case: no {variant} layout, width {w}")


def multi_case(rng, n_ropes: int, w: float, name: str, shape=SHAPE) -> TraceCase:
    """`n_ropes` gently curving ropes anywhere in the image, crossing wherever they happen to,
    every crossing at 20 degrees or more and away from the others and from the rope ends."""
    H, W = shape
    lo, hi = np.array([1.5 * w, 1.5 * w]), np.array([W, H]) - 1.5 * w
    centre = 0.5 * np.array([W, H])
    for _ in range(500):
        ropes = []
        phi0 = rng.uniform(0, np.pi)
        for k in range(n_ropes):
            # headings spread over half a turn: ropes cross at wide-enough angles
            phi = phi0 + k * np.pi / n_ropes + rng.uniform(-0.15, 0.15)
            mid = centre + rng.uniform(-0.3, 0.3, 2) * np.array([W, H])
            half = int(0.6 * np.hypot(W, H))
            kk = _smooth_curvature(rng, 2 * half, 1.0, 1.0 / (5.0 * w), 8 * w)
            fw = _curve(mid, phi, kk[:half], 1.0)
            bw = _curve(mid, phi + np.pi, -kk[half:], 1.0)
            parts = []
            for p in (fw, bw):
                out = np.nonzero(np.any((p < lo) | (p > hi), axis=1))[0]
                n = out[0] if len(out) else len(p)
                parts.append(p[: max(int(n * rng.uniform(0.7, 1.0)), 2)])
            r = np.concatenate([parts[1][::-1], parts[0][1:]])
            if len(r) > 8 * w:
                ropes.append(r)
        if len(ropes) < n_ropes:
            continue
        flat = [np.column_stack([r, np.zeros(len(r))]) for r in ropes]
        cr = crossings_of(flat)
        if len(cr) < min(n_ropes - 1, 2) or any(c["angle_deg"] < 20 for c in cr):
            continue
        xy = np.array([c["xy"] for c in cr]).reshape(-1, 2)
        if len(xy) > 1:
            dd = np.linalg.norm(xy[:, None] - xy[None], axis=2) + 1e9 * np.eye(len(xy))
            if dd.min() < 3 * w:
                continue
        ends = np.array([p for r in ropes for p in (r[0], r[-1])])
        if len(xy) and np.min(np.linalg.norm(xy[:, None] - ends[None], axis=2)) < 3 * w:
            continue
        reach = max((w / np.sin(np.radians(0.5 * c["angle_deg"])) for c in cr), default=0.0)
        if not _clear(ropes, w, list(xy), reach):
            continue
        out = _lift(ropes, w, list(xy), rng)
        if len(crossings_of(out)) != len(cr):
            continue
        return TraceCase(name, "multi", w, out, shape, {"ropes": n_ropes, "crossings": len(cr)})
    raise RuntimeError(f"multi_case: no layout with {n_ropes} ropes, width {w}")


def case_set(seed: int = 0, shape: tuple[int, int] = SHAPE) -> list[TraceCase]:
    """The benchmark set: crossings and loops at every angle x width (8 x 4 each), contact
    stretches (2 variants x 4 widths x 2) and 1-4 ropes (4 x 4 widths)."""
    root = np.random.SeedSequence(seed)
    cases: list[TraceCase] = []

    def rng():
        return np.random.default_rng(root.spawn(1)[0])

    for a in ANGLES:
        for w in WIDTHS:
            cases.append(crossing_case(rng(), a, w, f"crossing_{a:02d}deg_w{w}", shape))
    for a in ANGLES:
        for w in WIDTHS:
            cases.append(loop_case(rng(), a, w, f"loop_{a:02d}deg_w{w}", shape))
    for v in ("pair", "racket"):
        for w in WIDTHS:
            for k in range(2):
                cases.append(contact_case(rng(), v, w, f"contact_{v}_w{w}_{k}", shape))
    for n in (1, 2, 3, 4):
        for w in WIDTHS:
            cases.append(multi_case(rng(), n, w, f"multi_{n}ropes_w{w}", shape))
    return cases


# ---------------------------------------------------------------- fixtures on disk

FIXTURES = (
    "crossing_10deg_w16",
    "crossing_15deg_w40",
    "crossing_20deg_w8",
    "crossing_90deg_w24",
    "loop_10deg_w24",
    "loop_15deg_w8",
    "loop_30deg_w40",
    "contact_pair_w16_0",
    "contact_pair_w40_1",
    "contact_racket_w24_0",
    "multi_3ropes_w16",
    "multi_4ropes_w24",
)


def save_case(case: TraceCase, folder: Path) -> Path:
    """Write `<folder>/<name>.png` (the mask, 1 bit) and `<name>.json` (the truth, ropes every
    2nd point to 0.1 px) atomically."""
    import cv2

    from core.data.atomic import atomic_write_bytes, atomic_write_json

    folder.mkdir(parents=True, exist_ok=True)
    ok, png = cv2.imencode(".png", case.mask(), [cv2.IMWRITE_PNG_BILEVEL, 1])
    if not ok:
        raise RuntimeError(f"could not encode the mask of {case.name}")
    atomic_write_bytes(folder / f"{case.name}.png", png.tobytes())
    d = case.to_dict()
    d["ropes"] = [np.round(np.r_[r[::2], r[-1:]], 1).tolist() for r in case.ropes]
    atomic_write_json(folder / f"{case.name}.json", d, indent=None)
    return folder / f"{case.name}.png"


def load_case(png: Path) -> tuple[TraceCase, np.ndarray]:
    """A saved case and its mask (uint8 0/255) from `<name>.png` and `<name>.json`."""
    import json

    import cv2

    mask = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise ValueError(f"{png}: not a readable PNG mask")
    case = TraceCase.from_dict(json.loads(png.with_suffix(".json").read_text()))
    return case, mask


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description="Write trace cases (mask PNG + truth JSON).")
    ap.add_argument("out", type=Path, help="folder to write into")
    ap.add_argument("--seed", type=int, default=0, help="case_set seed")
    ap.add_argument("--all", action="store_true", help="every case, not only the test fixtures")
    args = ap.parse_args()
    for case in case_set(args.seed):
        if args.all or case.name in FIXTURES:
            print(save_case(case, args.out))


if __name__ == "__main__":
    main()
