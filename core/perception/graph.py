"""Skeleton graph of a binary rope image: medial-axis pixels traced into nodes and edges.

Nodes are rope ends and junctions (clusters of skeleton pixels with more than two neighbours);
edges are the pixel chains between them. Spur pruning removes the short side branches that
thinning grows from ragged edges and blunt rope ends. Coordinates are (x, y) = (column, row).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

_NB = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])


@dataclass
class Edge:
    """A chain of skeleton points from node `a` (pts[0]) to node `b` (pts[-1]), (K, 2) as (x, y)."""

    a: int
    b: int
    pts: np.ndarray

    @property
    def length(self) -> float:
        if len(self.pts) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.pts, axis=0), axis=1).sum())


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


def _trace_pixels(skel: np.ndarray) -> Graph:
    """Skeleton pixels -> graph, vectorised: node pixels (not exactly two 8-neighbours) grouped
    into clusters (one node each, at their centroid); the chains of two-neighbour pixels between
    them become edges, ordered by a depth-first walk; chains with no node are closed rings."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components, depth_first_order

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
    r = np.repeat(np.arange(n), 8)
    c = nb.ravel()
    ok = c >= 0
    r, c = r[ok], c[ok]
    xy = np.column_stack([xs - 1, ys - 1]).astype(np.float64)

    def components(sel: np.ndarray) -> np.ndarray:
        adj = coo_matrix((np.ones(int(sel.sum())), (r[sel], c[sel])), shape=(n, n)).tocsr()
        return connected_components(adj, directed=False)[1]

    # node clusters: one graph node each, at the cluster's centroid
    lab_n = components(is_node[r] & is_node[c])
    _, inv = np.unique(lab_n[is_node], return_inverse=True)
    cnt = np.bincount(inv)
    cx = np.bincount(inv, weights=xy[is_node, 0]) / cnt
    cy = np.bincount(inv, weights=xy[is_node, 1]) / cnt
    node_of = np.full(n, -1, np.int64)
    first = g._next_node
    for x, y in zip(cx, cy, strict=True):
        g.add_node(np.array([x, y]))
    node_of[is_node] = inv + first
    # chains of two-neighbour pixels: one edge each
    chain = ~is_node[r] & ~is_node[c]
    adj = coo_matrix((np.ones(int(chain.sum())), (r[chain], c[chain])), shape=(n, n)).tocsr()
    lab_c = connected_components(adj, directed=False)[1]
    chain_deg = np.diff(adj.indptr)
    free = np.nonzero(~is_node)[0]
    if len(free) == 0:  # nothing but ends and junction pixels (a speck): no edges
        return g
    order = np.argsort(lab_c[free], kind="stable")
    free = free[order]
    starts = np.r_[0, np.nonzero(np.diff(lab_c[free]))[0] + 1, len(free)]
    for k in range(len(starts) - 1):
        comp = free[starts[k] : starts[k + 1]]
        ends = comp[chain_deg[comp] < 2]
        ring = len(ends) == 0
        seq = depth_first_order(
            adj, int(comp[0] if ring else ends[0]), directed=False, return_predecessors=False
        )
        if ring:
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
