"""Skeleton graph of a binary rope image: medial-axis pixels traced into nodes and edges.

Nodes are rope ends and junctions (clusters of skeleton pixels with more than two neighbours);
edges are the pixel chains between them. Spur pruning removes the short side branches that
thinning grows from ragged edges and blunt rope ends. Coordinates are (x, y) = (column, row).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

_OFFSETS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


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
    skel = skel.astype(bool)
    h, w = skel.shape
    count = ndimage.convolve(skel.astype(np.uint8), np.ones((3, 3), np.uint8), mode="constant")
    count = np.where(skel, count.astype(np.int32) - 1, 0)
    node_px = skel & (count != 2)
    labels, n_lab = ndimage.label(node_px, structure=np.ones((3, 3)))
    g = Graph()
    lab2node: dict[int, int] = {}
    if n_lab:
        idx = np.arange(1, n_lab + 1)
        cy = ndimage.mean(np.indices(skel.shape)[0], labels, idx)
        cx = ndimage.mean(np.indices(skel.shape)[1], labels, idx)
        for k, lab in enumerate(idx):
            lab2node[int(lab)] = g.add_node(np.array([cx[k], cy[k]]))

    visited = np.zeros_like(skel)

    def nbrs(r: int, c: int) -> list[tuple[int, int]]:
        out = []
        for dr, dc in _OFFSETS:
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and skel[rr, cc]:
                out.append((rr, cc))
        return out

    direct: set[tuple[int, int]] = set()
    rows, cols = np.nonzero(node_px)
    for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
        la = int(labels[r, c])
        for q in nbrs(r, c):
            if node_px[q]:
                lb = int(labels[q])
                key = (min(la, lb), max(la, lb))
                if lb != la and key not in direct:
                    direct.add(key)
                    g.add_edge(lab2node[la], lab2node[lb], np.array([[c, r], [q[1], q[0]]], float))
                continue
            if visited[q]:
                continue
            path = [(r, c), q]
            visited[q] = True
            prev, cur = (r, c), q
            end_lab = None
            while True:
                nxt = [p for p in nbrs(*cur) if p != prev]
                nxt_nodes = [p for p in nxt if node_px[p]]
                if nxt_nodes:
                    # reached a node pixel: the edge ends in that node's cluster
                    p = nxt_nodes[0]
                    path.append(p)
                    end_lab = int(labels[p])
                    break
                nxt = [p for p in nxt if not visited[p]]
                if not nxt:
                    break
                prev, cur = cur, nxt[0]
                visited[cur] = True
                path.append(cur)
            if end_lab is None:
                continue
            pts = np.array([[p[1], p[0]] for p in path], float)
            g.add_edge(lab2node[la], lab2node[end_lab], pts)

    # pure cycles: skeleton components where every pixel has exactly two neighbours
    rest = skel & ~node_px & ~visited
    if rest.any():
        lab2, n2 = ndimage.label(rest, structure=np.ones((3, 3)))
        for lab in range(1, n2 + 1):
            rr, cc = np.nonzero(lab2 == lab)
            start = (int(rr[0]), int(cc[0]))
            path = [start]
            visited[start] = True
            prev, cur = None, start
            while True:
                nxt = [p for p in nbrs(*cur) if p != prev and (not visited[p] or p == start)]
                nxt = [p for p in nxt if not (p == start and len(path) < 3)]
                if not nxt:
                    break
                if start in nxt and len(path) > 2:
                    path.append(start)
                    break
                prev, cur = cur, nxt[0]
                visited[cur] = True
                path.append(cur)
            if len(path) < 4:
                continue
            pts = np.array([[p[1], p[0]] for p in path], float)
            nid = g.add_node(pts[0])
            g.add_edge(nid, nid, pts)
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
