"""Skeleton graph of a binary rope image: medial-axis pixels traced into nodes and edges.

Nodes are rope ends and junctions (clusters of skeleton pixels with more than two neighbours);
edges are the pixel chains between them. Spur pruning removes the short side branches that
thinning grows from ragged edges and blunt rope ends. Coordinates are (x, y) = (column, row).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

_NB = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])


@dataclass
class Edge:
    """A chain of skeleton points from node `a` (pts[0]) to node `b` (pts[-1]), (K, 2) as (x, y)."""

    a: int
    b: int
    pts: np.ndarray

    @property
    def length(self) -> float:
        """Arc length of pts (remembered until pts is replaced; pts is never edited in place)."""
        pts = self.pts
        known = self.__dict__.get("_length")
        if known is not None and known[0] is pts:
            return known[1]
        length = 0.0 if len(pts) < 2 else float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        self.__dict__["_length"] = (pts, length)
        return length


@dataclass
class Graph:
    """Nodes (id -> (x, y)) and edges (id -> Edge); incidences are (edge_id, side 0|1)."""

    nodes: dict[int, np.ndarray] = field(default_factory=dict)
    edges: dict[int, Edge] = field(default_factory=dict)
    _next_node: int = 0
    _next_edge: int = 0

    def add_node(self, pos: np.ndarray) -> int:
        nid = self._next_node
        self._next_node += 1
        self.nodes[nid] = np.asarray(pos, dtype=np.float64)
        return nid

    def add_edge(self, a: int, b: int, pts: np.ndarray) -> int:
        eid = self._next_edge
        self._next_edge += 1
        self.edges[eid] = Edge(a, b, np.asarray(pts, dtype=np.float64))
        return eid

    def incidences(self) -> dict[int, list[tuple[int, int]]]:
        """For every node, the (edge, side) pairs touching it (a self-loop appears twice)."""
        inc: dict[int, list[tuple[int, int]]] = {n: [] for n in self.nodes}
        for eid, e in self.edges.items():
            inc[e.a].append((eid, 0))
            inc[e.b].append((eid, 1))
        return inc

    def degree(self) -> dict[int, int]:
        return {n: len(v) for n, v in self.incidences().items()}

    def branch_points(self, eid: int, side: int) -> np.ndarray:
        """The edge's points oriented away from the node at `side`."""
        pts = self.edges[eid].pts
        return pts if side == 0 else pts[::-1]

    def remove_edge(self, eid: int) -> None:
        del self.edges[eid]

    def drop_isolated_nodes(self) -> None:
        deg = self.degree()
        for n in [n for n, d in deg.items() if d == 0]:
            del self.nodes[n]

    def merge_degree_two(self) -> None:
        """Join the two edges at every node of degree 2 into one (a pure loop keeps one node)."""
        changed = True
        while changed:
            changed = False
            inc = self.incidences()
            for n, lst in inc.items():
                if len(lst) != 2 or lst[0][0] == lst[1][0]:
                    continue
                (e1, s1), (e2, s2) = lst
                p1 = self.branch_points(e1, s1)[::-1]  # ends at n
                p2 = self.branch_points(e2, s2)  # starts at n
                a = self.edges[e1].b if s1 == 0 else self.edges[e1].a
                b = self.edges[e2].b if s2 == 0 else self.edges[e2].a
                pts = np.concatenate([p1, p2[1:]], axis=0)
                del self.edges[e1], self.edges[e2], self.nodes[n]
                self.add_edge(a, b, pts)
                changed = True
                break


@njit(cache=True, nogil=True)
def _clusters_and_chains(nb, is_node, xy):
    """Node pixels grouped into 8-connected clusters (labelled in order of their first pixel,
    with centroids), and the chains of the other pixels, each walked from its first end (a
    ring from its first pixel, towards its lower neighbour), in order of their first pixel.

    Returns (cluster of each pixel (-1: none), centroids (m, 2), walk (pixels, chain after
    chain), chain starts in walk (c + 1), whether each chain is a ring)."""
    n = len(is_node)
    lab = np.full(n, -1, np.int64)
    stack = np.empty(n, np.int64)
    cx = np.zeros(n)
    cy = np.zeros(n)
    cnt = np.zeros(n)
    m = 0
    for i in range(n):  # clusters, labelled in order of their lowest pixel
        if not is_node[i] or lab[i] >= 0:
            continue
        lab[i] = m
        top = 0
        stack[0] = i
        while top >= 0:
            p = stack[top]
            top -= 1
            for j in range(8):
                q = nb[p, j]
                if q >= 0 and is_node[q] and lab[q] < 0:
                    lab[q] = m
                    top += 1
                    stack[top] = q
        m += 1
    for i in range(n):  # centroids, summed in pixel order
        if lab[i] >= 0:
            cx[lab[i]] += xy[i, 0]
            cy[lab[i]] += xy[i, 1]
            cnt[lab[i]] += 1.0
    cent = np.empty((m, 2))
    for k in range(m):
        cent[k, 0] = cx[k] / cnt[k]
        cent[k, 1] = cy[k] / cnt[k]
    # chains: members by flood fill, then a walk from the lowest end
    seen = np.zeros(n, np.bool_)
    walked = np.zeros(n, np.bool_)
    walk = np.empty(n, np.int64)
    starts = np.empty(n + 1, np.int64)
    ring = np.empty(n, np.bool_)
    members = np.empty(n, np.int64)
    n_walk = 0
    n_chain = 0
    for i in range(n):
        if is_node[i] or seen[i]:
            continue
        seen[i] = True
        n_mem = 0
        top = 0
        stack[0] = i
        first_end = -1
        while top >= 0:
            p = stack[top]
            top -= 1
            members[n_mem] = p
            n_mem += 1
            deg = 0
            for j in range(8):
                q = nb[p, j]
                if q >= 0 and not is_node[q]:
                    deg += 1
                    if not seen[q]:
                        seen[q] = True
                        top += 1
                        stack[top] = q
            if deg < 2 and (first_end < 0 or p < first_end):
                first_end = p
        starts[n_chain] = n_walk
        ring[n_chain] = first_end < 0
        cur = i if first_end < 0 else first_end  # i: the chain's lowest pixel
        while cur >= 0:
            walked[cur] = True
            walk[n_walk] = cur
            n_walk += 1
            nxt = -1
            for j in range(8):
                q = nb[cur, j]
                if q >= 0 and not is_node[q] and not walked[q] and (nxt < 0 or q < nxt):
                    nxt = q
            cur = nxt
        n_chain += 1
    starts[n_chain] = n_walk
    return lab, cent, walk[:n_walk], starts[: n_chain + 1], ring[:n_chain]


def _trace_pixels(skel: np.ndarray) -> Graph:
    """Skeleton pixels -> graph: node pixels (not exactly two 8-neighbours) grouped into
    clusters (one node each, at their centroid); the chains of two-neighbour pixels between
    them become edges, walked end to end; chains with no node are closed rings."""
    pad = np.pad(np.asarray(skel, bool), 1)
    ys, xs = np.nonzero(pad)
    n = len(ys)
    g = Graph()
    if n == 0:
        return g
    idx = np.full(pad.shape, -1, np.int64)
    idx[ys, xs] = np.arange(n)
    nb = idx[ys[:, None] + _NB[:, 0], xs[:, None] + _NB[:, 1]]  # (n, 8), -1 = none
    is_node = (nb >= 0).sum(axis=1) != 2
    xy = np.column_stack([xs - 1, ys - 1]).astype(np.float64)
    lab, cent, walk, starts, rings = _clusters_and_chains(nb, is_node, xy)
    first = g._next_node
    for x, y in cent:
        g.add_node(np.array([x, y]))
    node_of = np.where(lab >= 0, lab + first, -1)
    for k in range(len(rings)):
        seq = walk[starts[k] : starts[k + 1]]
        if rings[k]:
            if len(seq) < 3:
                continue
            pts = xy[np.r_[seq, seq[:1]]]
            nid = g.add_node(pts[0])
            g.add_edge(nid, nid, pts)
            continue
        head = [q for q in nb[seq[0]] if q >= 0 and is_node[q]]
        tail = [q for q in nb[seq[-1]] if q >= 0 and is_node[q]]
        if len(seq) == 1:
            if len(head) < 2:
                continue
            head, tail = head[:1], head[1:2]
        if not head or not tail:
            continue
        pts = np.concatenate([xy[head[:1]], xy[seq], xy[tail[:1]]])
        g.add_edge(int(node_of[head[0]]), int(node_of[tail[0]]), pts)
    return g


def prune_spurs(g: Graph, spur_len: float, min_component: float) -> None:
    """Remove end branches shorter than spur_len hanging off junctions, and tiny fragments."""
    for _ in range(20):
        g.merge_degree_two()
        inc = g.incidences()
        deg = {n: len(v) for n, v in inc.items()}
        remove: set[int] = set()
        for n, lst in inc.items():
            if deg[n] < 3:
                continue
            spurs = []
            for eid, side in lst:
                e = g.edges[eid]
                other = e.b if side == 0 else e.a
                if other != n and deg[other] == 1 and e.length < spur_len:
                    spurs.append((e.length, eid))
            if not spurs:
                continue
            spurs.sort()
            if len(spurs) == deg[n]:  # a small star: keep its two longest arms
                spurs = spurs[:-2]
            remove.update(eid for _, eid in spurs)
        # tiny self-loops at a junction (thinning artefacts around a speck)
        for eid, e in g.edges.items():
            if e.a == e.b and deg[e.a] > 2 and e.length < spur_len:
                remove.add(eid)
        # isolated short fragments (end to end)
        for eid, e in g.edges.items():
            if deg[e.a] == 1 and deg[e.b] == 1 and e.length < min_component:
                remove.add(eid)
        if not remove:
            break
        for eid in remove:
            g.remove_edge(eid)
        g.drop_isolated_nodes()
    g.merge_degree_two()
    g.drop_isolated_nodes()


def skeleton_graph(skel: np.ndarray, spur_len: float = 0.0, min_component: float = 0.0) -> Graph:
    """Trace a one-pixel-wide skeleton image into a pruned graph of ends, junctions and edges."""
    g = _trace_pixels(skel)
    g.drop_isolated_nodes()
    prune_spurs(g, spur_len, min_component)
    return g
