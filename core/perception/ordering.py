"""Ordering stage: walk the paired skeleton graph into ordered paths, one per rope strand chain.

Each path starts at a rope end (a free end, or an end touching the rope) and continues through
every junction along the paired branch, so it passes each crossing once per strand. Closed
rings come back as closed paths. Inside a junction the thinned skeleton bends towards the
junction centre, so branch ends are trimmed there and bridged with a cubic Hermite curve.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from core.data.polyline import cumulative_arc_length, points_at, segment_pairs, within
from core.perception.crossings import Junction, direction_along
from core.perception.graph import Graph


@dataclass
class Pass:
    """A path going through a junction: at which point index and along which branch pair."""

    junction: int
    index: int
    pair: int


@dataclass
class TracedPath:
    """One ordered chain of (x, y) points, with the junctions it passes and how it ends."""

    pts: np.ndarray
    passes: list[Pass] = field(default_factory=list)
    closed: bool = False
    start_kind: str = "free"  # "free" end, "touch" (end touching the rope), "loop"
    end_kind: str = "free"

    def reversed(self) -> TracedPath:
        m = len(self.pts)
        return TracedPath(
            pts=self.pts[::-1].copy(),
            passes=[Pass(p.junction, m - 1 - p.index, p.pair) for p in self.passes][::-1],
            closed=self.closed,
            start_kind=self.end_kind,
            end_kind=self.start_kind,
        )

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.diff(self.pts, axis=0), axis=1).sum())


def _trim(pts: np.ndarray, t_start: float, t_end: float) -> np.ndarray:
    s = cumulative_arc_length(pts)
    L = s[-1]
    if t_start + t_end >= 0.8 * L:  # too short to trim both ends: keep the middle point
        scale = 0.8 * L / max(t_start + t_end, 1e-9)
        t_start, t_end = t_start * scale, t_end * scale
    keep = (s >= t_start) & (s <= L - t_end)
    out = pts[keep]
    if len(out) == 0:
        mid = points_at(pts, 0.5 * L, s)
        out = mid[None]
    return out


def end_tangent(pts: np.ndarray, at_end: bool, span: float) -> np.ndarray:
    """Unit xy direction leaving the path at its start (or end), read over `span` of arc length."""
    if not at_end:
        return direction_along(pts, 0.0, span)
    d = direction_along(pts[::-1], 0.0, span)
    return -d if d.any() else d


def hermite(
    p0: np.ndarray, t0: np.ndarray, p1: np.ndarray, t1: np.ndarray, step: float
) -> np.ndarray:
    """Points strictly between p0 and p1 on a cubic Hermite curve with unit tangents t0, t1."""
    d = float(np.linalg.norm(p1 - p0))
    n = max(int(np.ceil(d / max(step, 1e-9))), 2)
    s = np.linspace(0, 1, n + 1)[1:-1, None]
    m0, m1 = t0 * d, t1 * d
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1


def order_paths(g: Graph, junctions: dict[int, Junction], width: float) -> list[TracedPath]:
    """Walk every edge once, through junction pairings, into ordered paths."""
    deg = g.degree()
    through: dict[tuple[int, int], tuple[tuple[int, int], int]] = {}
    for j in junctions.values():
        for k, (a, b) in enumerate(j.pairs):
            through[j.branches[a]] = (j.branches[b], k)
            through[j.branches[b]] = (j.branches[a], k)

    def node_at(eid: int, side: int) -> int:
        e = g.edges[eid]
        return e.a if side == 0 else e.b

    def is_junction(n: int) -> bool:
        return deg.get(n, 0) >= 3

    trim = 1.0 * width
    starts: list[tuple[tuple[int, int], str]] = []
    for n, d in deg.items():
        if d == 1:
            eid = next(k for k, e in g.edges.items() if e.a == n or e.b == n)
            starts.append(((eid, 0 if g.edges[eid].a == n else 1), "free"))
    for j in junctions.values():
        for t in j.terminating:
            starts.append((j.branches[t], "touch"))
    used: set[int] = set()
    paths: list[TracedPath] = []

    def walk(start: tuple[int, int], kind: str) -> TracedPath:
        chunks: list[np.ndarray] = []
        passes: list[Pass] = []
        eid, side = start
        first_eid = eid
        closed = False
        end_kind = "free"
        count = 0
        while True:
            used.add(eid)
            pts = g.branch_points(eid, side)
            n0, n1 = node_at(eid, side), node_at(eid, 1 - side)
            seg = _trim(pts, trim if is_junction(n0) else 0.0, trim if is_junction(n1) else 0.0)
            if chunks:
                prev = chunks[-1]
                if is_junction(n0):
                    t0 = end_tangent(prev, True, width)
                    t1 = end_tangent(seg, False, width)
                    bridge = hermite(prev[-1], t0, seg[0], t1, 1.0 if width > 2 else 0.5)
                    idx = sum(len(c) for c in chunks) + len(bridge) // 2
                    passes.append(Pass(n0, idx, through[(eid, side)][1]))
                    chunks.append(bridge)
                else:
                    seg = seg[1:] if len(seg) > 1 and np.allclose(seg[0], prev[-1]) else seg
            chunks.append(seg)
            count += 1
            nxt = through.get((eid, 1 - side))
            if nxt is None:
                end_kind = "free" if deg.get(n1, 0) == 1 else "touch"
                break
            (eid2, side2), _ = nxt
            if eid2 in used:
                closed = eid2 == first_eid
                if closed and is_junction(n1):
                    last, first = chunks[-1], chunks[0]
                    t0 = end_tangent(last, True, width)
                    t1 = end_tangent(first, False, width)
                    bridge = hermite(last[-1], t0, first[0], t1, 1.0 if width > 2 else 0.5)
                    idx = sum(len(c) for c in chunks) + len(bridge) // 2
                    passes.append(Pass(n1, idx, nxt[1]))
                    chunks.append(bridge)
                    chunks.append(first[:1])
                end_kind = "loop" if closed else "touch"
                break
            eid, side = eid2, side2
            if count > 10 * max(len(g.edges), 1):
                break
        pts = np.concatenate([c for c in chunks if len(c)], axis=0)
        return TracedPath(pts, passes, closed, "loop" if closed else kind, end_kind)

    for start, kind in starts:
        if start[0] not in used:
            paths.append(walk(start, kind))
    for eid in list(g.edges):
        if eid not in used:
            paths.append(walk((eid, 0), "loop"))
    return paths


def chain_paths(
    paths: list[TracedPath], width: float, max_gap: float
) -> tuple[TracedPath, list[str]]:
    """Join the pieces of one rope into one path end to end (bridging gaps up to max_gap).

    Pieces arise where the rope was occluded or left the views. Ends are joined greedily by
    gap length plus a bending penalty; pieces that cannot be joined are dropped with a warning.
    """
    warnings: list[str] = []
    if not paths:
        raise ValueError("chain_paths needs at least one path")
    open_paths = [p for p in paths if not p.closed]
    closed = [p for p in paths if p.closed]
    if not open_paths:
        best = max(closed, key=lambda p: p.length)
        warnings.append("the rope forms a closed ring: no rope end was found")
        return best, warnings
    if closed:
        warnings.append(
            f"dropped {len(closed)} closed ring(s) of {sum(p.length for p in closed):.0f} px "
            "not connected to the rope"
        )
    pieces = list(open_paths)
    while len(pieces) > 1:
        best = None
        for i, a in enumerate(pieces):
            for j, b in enumerate(pieces):
                if i == j:
                    continue
                for ra in (False, True):  # join end of a (maybe reversed) to start of b
                    pa = a.reversed() if ra else a
                    for rb in (False, True):
                        pb = b.reversed() if rb else b
                        gap = pb.pts[0] - pa.pts[-1]
                        dist = float(np.linalg.norm(gap))
                        if dist > max_gap:
                            continue
                        ta = end_tangent(pa.pts, True, 2 * width)
                        tb = end_tangent(pb.pts, False, 2 * width)
                        u = gap / dist if dist > 0 else ta
                        bend = (1 - ta @ u) + (1 - u @ tb)
                        cost = dist + 2.0 * width * bend
                        if best is None or cost < best[0]:
                            best = (cost, i, j, pa, pb, dist)
        if best is None:
            keep = max(pieces, key=lambda p: p.length)
            lost = sum(p.length for p in pieces) - keep.length
            warnings.append(
                f"{len(pieces) - 1} rope piece(s) of {lost:.0f} px could not be joined "
                f"(gap > {max_gap:.0f} px): dropped"
            )
            pieces = [keep]
            break
        _, i, j, pa, pb, dist = best
        ta = end_tangent(pa.pts, True, 2 * width)
        tb = end_tangent(pb.pts, False, 2 * width)
        bridge = hermite(pa.pts[-1], ta, pb.pts[0], tb, 1.0)
        off = len(pa.pts) + len(bridge)
        joined = TracedPath(
            pts=np.concatenate([pa.pts, bridge, pb.pts]),
            passes=pa.passes + [Pass(p.junction, p.index + off, p.pair) for p in pb.passes],
            closed=False,
            start_kind=pa.start_kind,
            end_kind=pb.end_kind,
        )
        if dist > 1.5 * width:
            warnings.append(f"gap of {dist:.0f} px in the rope bridged (occlusion?)")
        pieces = [p for k, p in enumerate(pieces) if k not in (i, j)] + [joined]
    return pieces[0], warnings


def order_one_rope(
    g: Graph, junctions: dict[int, Junction], width: float, max_search: int = 6
) -> tuple[list[TracedPath], int]:
    """Order paths, re-pairing the least certain crossings when the first answer is not one
    open rope (a closed ring split off, or several pieces).

    A single rope is one path from end to end through every crossing: among the alternative
    pairings of the `max_search` least certain 4-way junctions, the one giving the fewest
    pieces and rings wins, then the straightest. Returns the paths and how many junctions
    were re-paired.
    """
    from itertools import product

    def quality(paths: list[TracedPath]) -> tuple[int, int]:
        return (sum(p.closed for p in paths), len(paths))

    paths = order_paths(g, junctions, width)
    if quality(paths) == (0, 1):
        return paths, 0
    cands = sorted((j for j in junctions.values() if len(j.options) > 1), key=lambda j: j.margin)[
        :max_search
    ]
    if not cands:
        return paths, 0
    original = {j.node: sorted(j.pairs) for j in cands}
    best = None
    for choice in product(*[range(min(len(j.options), 2)) for j in cands]):
        for j, c in zip(cands, choice, strict=True):
            j.pairs = list(j.options[c][1])
        q = quality(order_paths(g, junctions, width))
        score = (q, -sum(j.options[c][0] for j, c in zip(cands, choice, strict=True)), choice)
        if best is None or score < best:
            best = score
    if best[0] > quality(paths):  # nothing better than what we had: keep it
        for j in cands:
            j.pairs = [tuple(p) for p in original[j.node]]
        return paths, 0
    changed = 0
    for j, c in zip(cands, best[2], strict=True):
        j.pairs = list(j.options[c][1])
        if sorted(j.pairs) != original[j.node]:
            j.margin = 0.0
            changed += 1
    return order_paths(g, junctions, width), changed


def refine_crossing(pts: np.ndarray, ia: int, ib: int, reach: int) -> tuple[int, int]:
    """Move two pass indices to where the path's two strands actually cross in 2D (segment
    intersection within `reach` points of each); unchanged when they do not intersect."""
    n = len(pts)
    a0, a1 = max(ia - reach, 0), min(ia + reach, n - 2)
    b0, b1 = max(ib - reach, 0), min(ib + reach, n - 2)
    if a1 <= a0 or b1 <= b0:
        return ia, ib
    xy = np.asarray(pts, dtype=np.float64)[:, :2]
    P, R = xy[a0:a1], xy[a0 + 1 : a1 + 1] - xy[a0:a1]
    Q, S = xy[b0:b1], xy[b0 + 1 : b1 + 1] - xy[b0:b1]
    t, u, ok = segment_pairs(P, R, Q, S, eps=1e-12)  # P_i + t R_i = Q_j + u S_j
    hit = ok & within(t, "closed") & within(u, "closed")
    if abs(ia - ib) <= 2 * reach:  # one strand's window overlaps the other's: not a crossing
        i_idx = np.arange(a0, a1)[:, None]
        j_idx = np.arange(b0, b1)[None, :]
        hit &= np.abs(i_idx - j_idx) > 2
    if not hit.any():
        return ia, ib
    ii, jj = np.nonzero(hit)
    k = int(np.argmin(np.abs(a0 + ii - ia) + np.abs(b0 + jj - ib)))
    return int(a0 + ii[k] + round(float(t[ii[k], jj[k]]))), int(
        b0 + jj[k] + round(float(u[ii[k], jj[k]]))
    )
