"""Crossing detection on a skeleton graph: junctions, Y-Y merging, branch pairing.

Thinning turns a crossing into one 4-way junction (X) or, for shallow angles, two 3-way
junctions joined by a short edge (Y-Y); the latter are merged. At every junction the branches
are paired by the straightest continuation (least bending). A 3-way junction whose odd branch
ends there is a rope end touching the rope: a "touch", not a crossing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np
from numba import njit
from scipy import ndimage

from core.perception.graph import Graph


@dataclass
class Junction:
    """A graph node where branches meet: which branch continues which, and what kind it is."""

    node: int
    pos: np.ndarray
    branches: list[tuple[int, int]]  # (edge, side) incidences
    directions: np.ndarray  # (B, 2) unit vectors pointing away from the junction
    pairs: list[tuple[int, int]] = field(default_factory=list)  # indices into branches
    terminating: list[int] = field(default_factory=list)  # branches that end here (touching end)
    margin: float = 1.0  # how much straighter the chosen pairing is than the next best
    options: list = field(default_factory=list)  # (straightness, pairs), best first
    upper: int | None = None  # index into pairs of the strand on top, when the layers tell
    upper_margin: float = 0.0  # how clearly (height units), with `upper`
    contact: bool = False  # two strands side by side through a merged stretch: no crossing
    fixed: bool = False  # pairing decided from the footprint's shape: not to be re-paired
    halves: list[int] = field(default_factory=list)  # per branch, which of two merged nodes

    @property
    def kind(self) -> str:
        if self.contact or self.bridged:
            return "contact"
        if len(self.pairs) >= 2:
            return "crossing"
        if len(self.pairs) == 1 and self.terminating:
            return "touch"
        return "pass"

    @property
    def bridged(self) -> bool:
        """Two merged nodes whose pairs each stay at one node: strands passing side by side,
        bridged by the short edge between them (an H), not crossing through it (an X)."""
        if len(self.halves) != len(self.branches) or len(self.pairs) < 2:
            return False
        return all(self.halves[a] == self.halves[b] for a, b in self.pairs)


def _y_opening(g: Graph, node: int, via: int, width: float) -> float | None:
    """Angle (rad) between the two other branches of a 3-way node, seen from edge `via`."""
    inc = [(e, s) for e, s in g.incidences()[node] if e != via]
    if len(inc) != 2:
        return None
    d = [branch_direction(g.branch_points(e, s), width) for e, s in inc]
    return float(np.arccos(np.clip(d[0] @ d[1], -1.0, 1.0)))


def _contract(g: Graph, eid: int, limit: float, halves: dict | None = None) -> bool:
    """Contract edge `eid` (with any parallel edge shorter than `limit`: a hole) into one node,
    if that leaves a 4-way node. Returns whether it did; `halves[node]` then records the
    incidences of the merged node that came from the edge's far end."""
    e = g.edges[eid]
    deg = g.degree()
    internal = [
        k
        for k, f in g.edges.items()
        if {f.a, f.b} == {e.a, e.b} and f.a != f.b and f.length < limit
    ]
    if deg[e.a] + deg[e.b] - 2 * len(internal) != 4:
        return False
    a, b = e.a, e.b
    mids = [g.edges[k].pts[len(g.edges[k].pts) // 2] for k in internal]
    for k in internal:
        g.remove_edge(k)
    g.nodes[a] = np.mean(mids, axis=0)
    if halves is not None:
        halves[a] = {
            (k, side) for k, f in g.edges.items() for side in (0, 1) if (f.a, f.b)[side] == b
        }
    for f in g.edges.values():
        if f.a == b:
            f.a = a
        if f.b == b:
            f.b = a
    del g.nodes[b]
    return True


@dataclass
class StackedCrossing:
    """A crossing where one strand lies on the other along a stretch (contracted into `node`).

    `upper` / `lower`: the (edge, side) incidences at `node` that one strand uses, on top and
    underneath; `margin`: how clearly the arm heights tell them apart (height units)."""

    node: int
    upper: tuple[tuple[int, int], tuple[int, int]]
    lower: tuple[tuple[int, int], tuple[int, int]]
    margin: float


def _extend_arm(g: Graph, f: int, side: int, stem_half: np.ndarray) -> None:
    """Make edge f's end at `side` continue along `stem_half` (points from that end to the
    stretch's middle), so the path keeps the stretch's shape once the stem is contracted."""
    e = g.edges[f]
    if side == 0:
        e.pts = np.concatenate([stem_half[::-1], e.pts[1:]])
    else:
        e.pts = np.concatenate([e.pts[:-1], stem_half])


def _left_normals(stem: np.ndarray) -> np.ndarray:
    """Unit normals to the left of a polyline's (smoothed) direction, one per point."""
    t = np.gradient(ndimage.gaussian_filter1d(stem, 2.0, axis=0, mode="nearest"), axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
    return np.column_stack([-t[:, 1], t[:, 0]])


def _offset_half(
    stem: np.ndarray, left: np.ndarray, k: int, side: float, width: float, at_start: bool
) -> np.ndarray:
    """Half of a stacked stretch (start..k or k..end) shifted to one side (`left`: the stem's
    left normals), most at its Y end and none in the middle, so the two strands cross there as
    an X instead of coinciding."""
    idx = np.arange(k + 1) if at_start else np.arange(k, len(stem))
    frac = (k - idx) / max(k, 1) if at_start else (idx - k) / max(len(stem) - 1 - k, 1)
    return stem[idx] + side * 0.2 * width * frac[:, None] * left[idx]


def _left_arm(g: Graph, arms: list[tuple[int, int]], travel: np.ndarray, width: float) -> int:
    """Which of a Y's two arms lies further to the left of `travel` (the stretch's direction)."""
    d = [branch_direction(g.branch_points(f, sd), 0.5 * width) for f, sd in arms]
    cross = [travel[0] * v[1] - travel[1] * v[0] for v in d]
    return int(np.argmax(cross))


def contract_stacked_edges(
    g: Graph,
    width: float,
    cover: Callable[[np.ndarray], float],
    arm_value: Callable[[np.ndarray], float],
    min_cover: float = 0.75,
    min_len: float = 1.5,
) -> dict[int, StackedCrossing]:
    """Contract edges between two 3-way nodes that lie on strands stacked on strands.

    Where two strands cross at a shallow angle and press together (a tight knot), one lies on
    the other along a stretch several widths long: thinning makes that stretch one edge
    between two Ys, which the rope passes twice. `cover(points)` is the fraction of the edge on
    such a stacked layer (from height); each edge covered by at least `min_cover` and at least
    `min_len` rope widths long becomes one 4-way crossing, most covered first (shorter ones are
    ordinary crossings thinned into two Ys, left to `merge_close_junctions`). Each Y's arms
    open to either side of the stretch and the strands cross inside it, so the left arm at one
    end continues as the right arm at the other. The strand whose arms start higher
    (`arm_value`, e.g. the top height just off the Y: it climbs onto the other) is on top.
    """
    out: dict[int, StackedCrossing] = {}
    while True:
        deg = g.degree()
        inc = g.incidences()
        cand = sorted(
            (-cover(e.pts), eid)
            for eid, e in g.edges.items()
            if e.a != e.b
            and deg[e.a] == 3
            and deg[e.b] == 3
            and min_len * width <= e.length < 12 * width
        )
        done = False
        for neg, eid in cand:
            if -neg < min_cover:
                break
            e = g.edges[eid]
            u, v = e.a, e.b
            arms_u = [(f, sd) for f, sd in inc[u] if f != eid]
            arms_v = [(f, sd) for f, sd in inc[v] if f != eid]
            if any({g.edges[f].a, g.edges[f].b} & {u, v} == {u, v} for f, _ in arms_u + arms_v):
                continue  # an arm joins the two Ys itself (a hole): not a plain stretch
            if any(g.edges[f].a == g.edges[f].b for f, _ in arms_u + arms_v):
                continue
            stem = e.pts
            # the Y's arms open to either side of the stretch; crossing strands swap sides
            lu = _left_arm(g, arms_u, branch_direction(stem, 0.6 * width), width)
            lv = _left_arm(g, arms_v, -branch_direction(stem[::-1], 0.6 * width), width)
            strand_a = (arms_u[lu], arms_v[1 - lv])
            strand_b = (arms_u[1 - lu], arms_v[lv])
            ha = sum(arm_value(g.branch_points(f, sd)) for f, sd in strand_a)
            hb = sum(arm_value(g.branch_points(f, sd)) for f, sd in strand_b)
            if not (np.isfinite(ha) and np.isfinite(hb)):
                continue
            upper, lower = (strand_a, strand_b) if ha >= hb else (strand_b, strand_a)
            k, left = len(stem) // 2, _left_normals(stem)
            for i, (f, sd) in enumerate(arms_u):
                half = _offset_half(stem, left, k, 1.0 if i == lu else -1.0, width, True)
                _extend_arm(g, f, sd, half)
            for i, (f, sd) in enumerate(arms_v):
                half = _offset_half(stem, left, k, 1.0 if i == lv else -1.0, width, False)
                _extend_arm(g, f, sd, half[::-1])
            # no arm joins u and v (checked above), so two 3-way nodes always give one 4-way
            _contract(g, eid, e.length + 1e-6)
            out[u] = StackedCrossing(node=u, upper=upper, lower=lower, margin=0.5 * abs(ha - hb))
            done = True
            break
        if not done:
            return out


@dataclass
class MergedStretch:
    """Two strands through one stretch of double-width footprint, contracted into `node`.

    `strands`: the two (edge, side) incidence pairs that belong together; `crossing`: whether
    the strands swap sides inside the stretch (they cross) or stay side by side (contact)."""

    node: int
    strands: tuple[tuple[tuple[int, int], tuple[int, int]], ...]
    crossing: bool
    narrowest: float  # footprint width at the narrowest point inside, in rope widths


def _strand_offsets(
    stem: np.ndarray, wid: np.ndarray, width: float, k: int, swap: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Where the left and the right strand run inside a double-width stretch: each half a
    surplus width (footprint width - rope width) off the stem, to its own side; with `swap`
    they change sides at index k (where they cross). Returns (left-at-start, right-at-start)."""
    left = _left_normals(stem)
    off = np.clip(0.5 * (ndimage.gaussian_filter1d(wid, 1.5, mode="nearest") - width), 0, None)
    side = np.ones(len(stem))
    if swap:
        side[k + 1 :] = -1.0
    a = stem + (side * off)[:, None] * left
    b = stem - (side * off)[:, None] * left
    return a, b


def _double_end(
    g: Graph,
    wid: np.ndarray,
    dist: np.ndarray,
    arms: list[tuple[int, int]],
    into: np.ndarray,
    width: float,
    double: float,
) -> bool:
    """Whether a stretch carries two strands at one of its ends: its footprint is double width
    (>= `double` rope widths) just inside, or at least 1.25 widths with both other arms leaving
    backwards (within 75 degrees of straight back: a fork, not a T where a rope end touches)."""
    near = (dist >= 0.25 * width) & (dist <= 1.6 * width)
    if not near.any():
        return False
    top = float(wid[near].max()) / width
    if top >= double:
        return True
    if top < 1.25:
        return False
    back = [branch_direction(g.branch_points(f, sd), 0.6 * width) @ -into for f, sd in arms]
    return min(back) >= np.cos(np.radians(75.0))


def _stacked_index(
    stem: np.ndarray,
    s: np.ndarray,
    inner: np.ndarray,
    width: float,
    stacked_at: Callable[[np.ndarray], np.ndarray] | None,
) -> int | None:
    """Index (inside the stretch) of the middle of the stacked run on a stretch's stem, when
    at least half a rope width of it lies on strands stacked on strands; else None."""
    if stacked_at is None:
        return None
    on = np.asarray(stacked_at(stem), bool)
    if s[-1] * on.mean() < 0.5 * width or not (on & inner).any():
        return None
    idx = np.nonzero(on)[0]
    k = int(np.rint(np.average(idx, weights=np.gradient(s)[idx])))
    cand = np.nonzero(inner)[0]
    return int(cand[np.argmin(np.abs(cand - k))])


def merge_double_stretches(
    g: Graph,
    width: float,
    local_width: Callable[[np.ndarray], np.ndarray],
    min_len: float = 2.0,
    double: float = 1.5,
    cross_below: float = 1.35,
    only: set[int] | None = None,
    stacked_at: Callable[[np.ndarray], np.ndarray] | None = None,
) -> dict[int, MergedStretch]:
    """Contract stretches that carry two strands (edges of `min_len`+ rope widths between two
    3-way forks whose footprint is double width, >= `double` widths, next to both forks).

    Two strands meeting at a shallow angle, or lying side by side, merge into one blob whose
    skeleton is one edge between two forks. The footprint tells which: crossing strands
    coincide where they cross (the blob narrows to about one rope width, < `cross_below`),
    so each strand leaves on the other side (left arm at one fork continues as the right arm
    at the other); strands in contact keep their sides. Each strand is routed through the
    stretch half the surplus width off its centre, and the stretch becomes one 4-way node.
    Stretches of 1 to `min_len` widths count only when double width all along (contact).
    `only` limits the search to those edges. With `stacked_at` (whether skeleton points lie
    on strands stacked on strands, from height), a stretch with a stacked run inside is a
    crossing there even where the blob never narrows (strands in contact either side of it).
    """
    out: dict[int, MergedStretch] = {}
    done: set[int] = set()
    while True:
        deg = g.degree()
        inc = g.incidences()
        found = None
        for eid, e in g.edges.items():
            if eid in done or e.a == e.b or deg[e.a] != 3 or deg[e.b] != 3:
                continue
            if only is not None and eid not in only:
                continue
            if e.length < min(min_len, 1.0) * width:
                continue
            s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(e.pts, axis=0), axis=1))])
            wid = local_width(e.pts)
            arms_u = [(f, sd) for f, sd in inc[e.a] if f != eid]
            arms_v = [(f, sd) for f, sd in inc[e.b] if f != eid]
            if any({g.edges[f].a, g.edges[f].b} == {e.a, e.b} for f, _ in arms_u + arms_v):
                continue  # an arm joins the two forks itself (a hole): not a plain stretch
            sm = ndimage.gaussian_filter1d(wid, 1.5, mode="nearest")
            ends = (
                (s, arms_u, branch_direction(e.pts, 0.6 * width)),
                (s[-1] - s, arms_v, branch_direction(e.pts[::-1], 0.6 * width)),
            )
            if e.length < min_len * width:
                # short: only strands side by side all along (an X crossing thinned into two
                # Ys is never wider than 1.42 rope widths between them)
                if sm.min() < 1.6 * width:
                    continue
            elif not all(_double_end(g, sm, d, arms, t, width, double) for d, arms, t in ends):
                continue
            found = (eid, s, wid, arms_u, arms_v)
            break
        if found is None:
            return out
        eid, s, wid, arms_u, arms_v = found
        e = g.edges[eid]
        stem = e.pts
        inner = (s >= min(0.75 * width, 0.3 * s[-1])) & (
            s <= s[-1] - min(0.75 * width, 0.3 * s[-1])
        )
        smooth = ndimage.gaussian_filter1d(wid, 1.5, mode="nearest")
        k = int(np.argmin(np.where(inner, smooth, np.inf)))
        narrow = float(smooth[k] / width)
        crossing = narrow < cross_below and s[-1] >= min_len * width
        # strands in contact either side of a crossing: the blob never narrows, but one strand
        # lies on the other there (height)
        on_top = None if crossing else _stacked_index(stem, s, inner, width, stacked_at)
        if on_top is not None:
            crossing, k = True, on_top
        if not crossing:
            k = len(stem) // 2
        lu = _left_arm(g, arms_u, branch_direction(stem, 0.6 * width), width)
        lv = _left_arm(g, arms_v, -branch_direction(stem[::-1], 0.6 * width), width)
        left_u, right_u = arms_u[lu], arms_u[1 - lu]
        left_v, right_v = arms_v[lv], arms_v[1 - lv]
        a, b = _strand_offsets(stem, wid, width, k, crossing)
        # `a` starts on the left at the first fork (and ends on the right when they cross)
        _extend_arm(g, *left_u, a[: k + 1])
        _extend_arm(g, *right_u, b[: k + 1])
        end_a, end_b = (right_v, left_v) if crossing else (left_v, right_v)
        _extend_arm(g, *end_a, a[k:][::-1])
        _extend_arm(g, *end_b, b[k:][::-1])
        u = e.a
        _contract(g, eid, e.length + 1e-6)
        g.nodes[u] = stem[k].copy()
        strands = ((left_u, end_a), (right_u, end_b))
        out[u] = MergedStretch(node=u, strands=strands, crossing=crossing, narrowest=narrow)
        done.add(eid)


def merge_close_junctions(
    g: Graph, merge_len: float, width: float | None = None, halves: dict | None = None
) -> int:
    """Contract short edges between junctions (crossings thinned into two Ys).

    Two strands of width w crossing at angle a overlap over about w / sin(a / 2) along their
    bisector, so the allowed edge length grows for shallow crossings (read from the opening
    angle of each Y). Only two 3-way nodes that are each other's nearest junction merge, into
    one 4-way node, so a Y next to an unrelated T is left alone. Returns the number of merges;
    `halves` records which incidences of each merged node came from which Y (`_contract`).
    """
    merges = 0
    changed = True
    while changed:
        changed = False
        deg = g.degree()
        cand = sorted(
            (e.length, eid)
            for eid, e in g.edges.items()
            if e.a != e.b and deg[e.a] >= 3 and deg[e.b] >= 3 and e.length < 12 * (width or 1e9)
        )
        for length, eid in cand:
            e = g.edges[eid]
            limit = merge_len
            if width and deg[e.a] == 3 and deg[e.b] == 3:
                ang = [_y_opening(g, n, eid, width) for n in (e.a, e.b)]
                if all(a is not None for a in ang):
                    half = max(0.5 * float(np.mean(ang)), 0.15)
                    limit = min(max(merge_len, 1.2 * width / np.sin(half)), 12 * width)
            if length >= limit:
                continue
            # each Y merges with its nearest junction only (tight knots have several in reach)
            nearest = all(
                not (fid != eid and f.a != f.b and n in (f.a, f.b) and f.length < length)
                or deg[f.b if f.a == n else f.a] < 3
                for n in (e.a, e.b)
                for fid, f in g.edges.items()
            )
            if not nearest or not _contract(g, eid, limit, halves):
                continue
            merges += 1
            changed = True
            break
    return merges


@njit(cache=True, nogil=True)
def _direction_between(pts, t0, t1, frac0):
    """(unit vector from the point at arc length min(t0, frac0 L) to the one at min(t1, L),
    L) along the polyline pts (K, >= 2) of length L, read as `points_at` reads it."""
    n = len(pts)
    s = np.zeros(n)
    for i in range(1, n):
        seg = 0.0
        for k in range(pts.shape[1]):
            dk = pts[i, k] - pts[i - 1, k]
            seg += dk * dk
        s[i] = s[i - 1] + np.sqrt(seg)
    L = s[-1]
    out = np.zeros(3)
    out[2] = L
    if L <= 0:
        return out
    a, b = min(t0, frac0 * L), min(t1, L)
    vx = np.interp(b, s, pts[:, 0]) - np.interp(a, s, pts[:, 0])
    vy = np.interp(b, s, pts[:, 1]) - np.interp(a, s, pts[:, 1])
    norm = np.sqrt(vx * vx + vy * vy)
    if norm > 0:
        out[0], out[1] = vx / norm, vy / norm
    return out


def direction_along(pts: np.ndarray, t0: float, t1: float, frac0: float = 0.0) -> np.ndarray:
    """Unit xy direction along a polyline (K, D) of length L, from the point at arc length
    min(t0, frac0 L) to the one at min(t1, L); zeros when L is 0. Reads only the first
    ~t1 points when they reach that far (pixel paths: points about a pixel apart)."""
    if len(pts) < 2:
        return np.zeros(2)
    head = pts[: int(t1) + 3]
    d = _direction_between(np.ascontiguousarray(head, dtype=np.float64), t0, t1, frac0)
    if d[2] < t1 and len(head) < len(pts):
        d = _direction_between(np.ascontiguousarray(pts, dtype=np.float64), t0, t1, frac0)
    return d[:2]


def branch_direction(pts: np.ndarray, width: float) -> np.ndarray:
    """Unit direction of a branch leaving its junction, read between 0.5 and 2.5 rope widths."""
    return direction_along(pts, 0.5 * width, 2.5 * width, 0.3)


def matchings(items: list[int]) -> list[list[tuple[int, int]]]:
    """Every way of pairing up `items` (perfect matchings; an odd one out stays unpaired)."""
    if len(items) < 2:
        return [[]]
    first, rest = items[0], items[1:]
    out = []
    for k, other in enumerate(rest):
        remaining = rest[:k] + rest[k + 1 :]
        for m in matchings(remaining):
            out.append([(first, other), *m])
    return out


def pair_junction(
    g: Graph,
    node: int,
    branches: list[tuple[int, int]],
    width: float,
    branch_value: Callable[[np.ndarray], float] | None = None,
    value_scale: float = 1.0,
) -> Junction:
    """Pair a junction's branches by the straightest continuation (minimal total bending).

    `branch_value` (e.g. the median depth along a branch) adds a penalty for pairing branches
    whose values differ by much more than `value_scale`: one strand does not jump in depth.
    """
    dirs = np.array([branch_direction(g.branch_points(e, s), width) for e, s in branches])
    B = len(branches)
    j = Junction(node=node, pos=g.nodes[node].copy(), branches=list(branches), directions=dirs)
    straight = -(dirs @ dirs.T)  # 1 = straight continuation, -1 = folding back
    if branch_value is not None:
        vals = np.array([branch_value(g.branch_points(e, s)) for e, s in branches], float)
        diff = np.abs(vals[:, None] - vals[None, :]) / max(value_scale, 1e-12)
        straight = straight - np.nan_to_num(np.clip(diff - 1.0, 0.0, 4.0), nan=0.0)
    if B == 2:
        j.pairs = [(0, 1)]
        return j
    if B % 2 == 0 and B <= 6:
        scored = sorted(
            ((sum(straight[a, b] for a, b in m), m) for m in matchings(list(range(B)))),
            key=lambda t: -t[0],
        )
        j.pairs = list(scored[0][1])
        j.margin = float(scored[0][0] - scored[1][0]) if len(scored) > 1 else 1.0
        j.options = [(float(sc), list(m)) for sc, m in scored]
        return j
    # odd degree: the straightest pairs go through, the leftover branch ends here
    free = set(range(B))
    cand = sorted(((straight[a, b], a, b) for a, b in combinations(range(B), 2)), reverse=True)
    for _, a, b in cand:
        if a in free and b in free:
            j.pairs.append((a, b))
            free -= {a, b}
            if len(free) <= 1:
                break
    j.terminating = sorted(free)
    if len(cand) > 1:
        j.margin = float(cand[0][0] - cand[1][0])
    return j


def count_ends(g: Graph, junctions: dict[int, Junction]) -> int:
    """Rope ends the graph implies: free ends plus branches that end at a junction."""
    free = sum(1 for d in g.degree().values() if d == 1)
    return free + sum(len(j.terminating) for j in junctions.values())


def find_junctions(
    g: Graph,
    width: float,
    merge_len: float | None = None,
    branch_value: Callable[[np.ndarray], float] | None = None,
    value_scale: float = 1.0,
    expected_ends: int | None = None,
    stacked_cover: Callable[[np.ndarray], float] | None = None,
    arm_value: Callable[[np.ndarray], float] | None = None,
    local_width: Callable[[np.ndarray], np.ndarray] | None = None,
    stacked_at: Callable[[np.ndarray], np.ndarray] | None = None,
) -> dict[int, Junction]:
    """Merge Y-Y pairs, then pair the branches of every node of degree >= 2.

    With `stacked_cover` (fraction of an edge's points on strands lying on strands) and
    `arm_value` (top height just off a junction), edges between two Ys on such a layer are
    contracted first, whatever their length, and their pairing and upper strand come from the
    arm heights (`contract_stacked_edges`).

    With `local_width` (footprint width in px at skeleton points), stretches carrying two
    strands (a shallow crossing's blob, strands in contact) are contracted next, their pairing
    read from the footprint's shape (`merge_double_stretches`; with `stacked_at`, whether
    points lie on strands stacked on strands, also from the height).

    With `expected_ends` (2 for one rope), while the graph implies more rope ends than that,
    the closest two "touch" junctions joined by an edge (up to 8 rope widths) are taken to be
    one crossing thinned apart (tight knots press strands together after they cross).
    """
    stacked: dict[int, StackedCrossing] = {}
    if stacked_cover is not None and arm_value is not None:
        stacked = contract_stacked_edges(g, width, stacked_cover, arm_value)
    merged: dict[int, MergedStretch] = {}
    if local_width is not None:
        merged = merge_double_stretches(g, width, local_width, stacked_at=stacked_at)
    halves: dict[int, set] = {}
    merge_close_junctions(g, 2.5 * width if merge_len is None else merge_len, width, halves)

    def pair_all() -> dict[int, Junction]:
        out: dict[int, Junction] = {}
        for node, inc in g.incidences().items():
            if len(inc) >= 2:
                j = pair_junction(g, node, inc, width, branch_value, value_scale)
                if node in halves:
                    j.halves = [int(b in halves[node]) for b in j.branches]
                sc = stacked.get(node)
                if sc is not None and set(inc) == {*sc.upper, *sc.lower}:
                    at = {b: k for k, b in enumerate(j.branches)}
                    j.pairs = [(at[a], at[b]) for a, b in (sc.upper, sc.lower)]
                    j.upper, j.upper_margin, j.margin, j.options = 0, sc.margin, 1.0, []
                    j.fixed = True
                ms = merged.get(node)
                if ms is not None and set(inc) == {b for st in ms.strands for b in st}:
                    at = {b: k for k, b in enumerate(j.branches)}
                    j.pairs = [(at[a], at[b]) for a, b in ms.strands]
                    j.margin, j.options, j.fixed, j.contact = 1.0, [], True, not ms.crossing
                out[node] = j
        return out

    out = pair_all()
    if local_width is not None:
        # a stretch between two "touches" is more likely one crossing than two rope ends
        # touching side by side: look again with a lower bar for the double footprint
        touch = {n for n, j in out.items() if j.kind == "touch"}
        pairs = {k for k, e in g.edges.items() if e.a in touch and e.b in touch and e.a != e.b}
        if pairs:
            more = merge_double_stretches(
                g, width, local_width, double=1.4, only=pairs, stacked_at=stacked_at
            )
            if more:
                merged.update(more)
                out = pair_all()
    if expected_ends is None:
        return out
    for _ in range(12):
        if count_ends(g, out) <= expected_ends:
            break
        touch = {n for n, j in out.items() if j.kind == "touch"}
        cand = sorted(
            (e.length, eid)
            for eid, e in g.edges.items()
            if e.a != e.b and e.a in touch and e.b in touch and e.length < 8 * width
        )
        if not any(_contract(g, eid, 8 * width, halves) for _, eid in cand):
            break
        out = pair_all()
    return out
