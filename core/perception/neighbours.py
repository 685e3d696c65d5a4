"""Exact k-nearest-neighbour distances of a 3D cloud to itself, searched on a uniform grid.

The fused rope cloud is one point per 1.5 mm voxel, so a point's nearest neighbours lie in the
27 grid cells around it almost always: scanning those cells (numba) is ~10x cheaper than a k-d
tree query per point (scipy's cKDTree: ~2 us a point). The search widens shell by shell until
the k-th distance found is within the radius already covered, so the answer is exact for every
point, sparse or isolated ones included.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_MAX_CELLS = 1 << 23  # the dense cell table's size limit (int64 starts: 64 MB at most)
# the 9 columns of cells around a cell's own (x, y), its own first
_COLS = np.array([(0, 0)] + [(x, y) for x in (-1, 0, 1) for y in (-1, 0, 1) if x or y], np.int64)


@njit(cache=True, nogil=True)
def _bounds(P):
    """Per-axis minimum and maximum of the points (n, 3)."""
    lo = P[0].copy()
    hi = P[0].copy()
    for i in range(1, len(P)):
        for k in range(3):
            lo[k] = min(lo[k], P[i, k])
            hi[k] = max(hi[k], P[i, k])
    return lo, hi


@njit(cache=True, nogil=True)
def _grid_keys(P, lo, cell):
    """Each point's grid cell (n, 3), the grid's size and each point's cell as one integer."""
    n = len(P)
    keys = np.empty((n, 3), np.int64)
    dims = np.ones(3, np.int64)
    for i in range(n):
        for k in range(3):
            keys[i, k] = np.int64(np.floor((P[i, k] - lo[k]) / cell))
            dims[k] = max(dims[k], keys[i, k] + 1)
    flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    return keys, dims, flat


@njit(cache=True, nogil=True)
def _cell_table(flat: np.ndarray, n_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Points grouped by cell (a counting sort): `order` lists point indices cell by cell, the
    points of cell c are order[starts[c]:starts[c + 1]]."""
    starts = np.zeros(n_cells + 1, np.int64)
    for c in flat:
        starts[c + 1] += 1
    for c in range(n_cells):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    order = np.empty(len(flat), np.int64)
    for i in range(len(flat)):
        order[fill[flat[i]]] = i
        fill[flat[i]] += 1
    return order, starts


@njit(cache=True, nogil=True, inline="always")
def _insert(best, d2) -> None:
    """Put squared distance d2 into `best` (ascending, fixed length) if it is among the k least."""
    k = len(best)
    if d2 >= best[k - 1]:
        return
    j = k - 1
    while j > 0 and best[j - 1] > d2:
        best[j] = best[j - 1]
        j -= 1
    best[j] = d2


@njit(cache=True, nogil=True, inline="always")
def _least8(d2, m, best) -> None:
    """The 8 least of d2[:m], ascending, into best[:8]: each value is merged into eight
    running minima by min/max alone (no branch to mispredict, ~2x cheaper than `_insert`
    over the ~70 candidates of a point); best[k:] is left inf-padded for k < 8."""
    b0 = b1 = b2 = b3 = b4 = b5 = b6 = b7 = np.inf
    for t in range(m):
        v = d2[t]
        b7 = min(b7, max(b6, v))
        b6 = min(b6, max(b5, v))
        b5 = min(b5, max(b4, v))
        b4 = min(b4, max(b3, v))
        b3 = min(b3, max(b2, v))
        b2 = min(b2, max(b1, v))
        b1 = min(b1, max(b0, v))
        b0 = min(b0, v)
    k = len(best)
    for j, b in enumerate((b0, b1, b2, b3, b4, b5, b6, b7)):
        if j < k:
            best[j] = b


@njit(cache=True, nogil=True, inline="always")
def _scan(Ps, i, lo, hi, best) -> None:
    """Insert the squared distances from point i to points lo..hi-1 into `best` (ascending),
    leaving i itself out."""
    px, py, pz = Ps[i, 0], Ps[i, 1], Ps[i, 2]
    for s in range(lo, hi):
        if s == i:
            continue
        dx = px - Ps[s, 0]
        dy = py - Ps[s, 1]
        dz = pz - Ps[s, 2]
        _insert(best, dx * dx + dy * dy + dz * dz)


@njit(cache=True, nogil=True, inline="always")
def _gap2(p, lo_cell, hi_cell, cell) -> float:
    """Squared distance along one axis from coordinate p to the cells lo_cell..hi_cell."""
    a, b = lo_cell * cell, (hi_cell + 1) * cell
    if p < a:
        return (a - p) * (a - p)
    if p > b:
        return (p - b) * (p - b)
    return 0.0


@njit(cache=True, nogil=True)
def _widen(Ps, i, keys, lo, dims, starts, cell, r, best) -> None:
    """Go on searching for point i's neighbours from shell r (the shells before it are in
    `best`): shell by shell of cells at Chebyshev distance r from its own cell until the k-th
    distance is within the shells' reach, skipping cells farther than the k-th so far."""
    k = len(best)
    cx, cy, cz = keys[i, 0], keys[i, 1], keys[i, 2]
    px, py, pz = Ps[i, 0] - lo[0], Ps[i, 1] - lo[1], Ps[i, 2] - lo[2]
    r_max = max(dims[0], max(dims[1], dims[2]))
    while best[k - 1] > ((r - 1) * cell) ** 2 and r <= r_max + 1:
        # whole z columns on the shell's sides, the top and bottom cells inside
        z0, z1 = max(cz - r, 0), min(cz + r, dims[2] - 1)
        for ix in range(max(cx - r, 0), min(cx + r, dims[0] - 1) + 1):
            gx = _gap2(px, ix, ix, cell)
            if gx >= best[k - 1]:
                continue
            for iy in range(max(cy - r, 0), min(cy + r, dims[1] - 1) + 1):
                gxy = gx + _gap2(py, iy, iy, cell)
                if gxy >= best[k - 1]:
                    continue
                col = (ix * dims[1] + iy) * dims[2]
                if ix == cx - r or ix == cx + r or iy == cy - r or iy == cy + r:
                    if gxy + _gap2(pz, z0, z1, cell) < best[k - 1]:
                        _scan(Ps, i, starts[col + z0], starts[col + z1 + 1], best)
                    continue
                for iz in (cz - r, cz + r):
                    if 0 <= iz < dims[2] and gxy + _gap2(pz, iz, iz, cell) < best[k - 1]:
                        _scan(Ps, i, starts[col + iz], starts[col + iz + 1], best)
        r += 1


@njit(cache=True, nogil=True)
def _gather(Ps, starts, dims, cx, cy, cz, bx, by, bz) -> tuple[int, int]:
    """The points of the 27 cells around cell (cx, cy, cz) into bx, by, bz, as 9 runs of 3
    cells along z (contiguous in cell order), the centre run first: (count, where the centre
    cell's points start in the buffer)."""
    z0, z1 = max(cz - 1, 0), min(cz + 1, dims[2] - 1)
    m = 0
    own_at = 0
    for o in range(9):
        ix, iy = cx + _COLS[o, 0], cy + _COLS[o, 1]
        if not (0 <= ix < dims[0] and 0 <= iy < dims[1]):
            continue
        col = (ix * dims[1] + iy) * dims[2]
        s0 = starts[col + z0]
        if o == 0:
            own_at = starts[col + cz] - s0
        for s in range(s0, starts[col + z1 + 1]):
            bx[m], by[m], bz[m] = Ps[s, 0], Ps[s, 1], Ps[s, 2]
            m += 1
    return m, own_at


@njit(cache=True, nogil=True, fastmath={"nnan", "nsz"})
def _knn_kernel(P, order, keys, lo, dims, starts, k, cell) -> np.ndarray:
    """k nearest distances (n, k) of the points P, searched in cell order (`order`, `starts`
    from `_cell_table`, cells `keys`, grid origin lo). The points of one cell share their 27
    surrounding cells: those are gathered once and scanned for each; a point whose k-th
    distance is beyond one cell searches on (`_widen`)."""
    n = P.shape[0]
    Ps = np.empty((n, 3))  # points and cells in cell order
    ks = np.empty((n, 3), np.int64)
    for s in range(n):
        for a in range(3):
            Ps[s, a] = P[order[s], a]
            ks[s, a] = keys[order[s], a]
    out = np.empty((n, k), np.float64)
    best = np.empty(k, np.float64)
    most = 0
    for c in range(len(starts) - 1):
        most = max(most, starts[c + 1] - starts[c])
    bx = np.empty(27 * most, np.float64)  # the gathered points, one array per axis
    by = np.empty(27 * most, np.float64)
    bz = np.empty(27 * most, np.float64)
    d2 = np.empty(27 * most, np.float64)
    i = 0
    while i < n:
        cx, cy, cz = ks[i, 0], ks[i, 1], ks[i, 2]
        m, own_at = _gather(Ps, starts, dims, cx, cy, cz, bx, by, bz)
        own = (cx * dims[1] + cy) * dims[2] + cz
        for q in range(starts[own], starts[own + 1]):
            px, py, pz = Ps[q, 0], Ps[q, 1], Ps[q, 2]
            for t in range(m):  # branch-free: vectorised
                dx = px - bx[t]
                dy = py - by[t]
                dz = pz - bz[t]
                d2[t] = dx * dx + dy * dy + dz * dz
            d2[q - starts[own] + own_at] = np.inf  # the point itself
            if k <= 8:
                _least8(d2, m, best)
            else:
                best[:] = np.inf
                for t in range(m):
                    _insert(best, d2[t])
            if best[k - 1] > cell * cell:
                _widen(Ps, q, ks, lo, dims, starts, cell, 2, best)
            for j in range(k):
                out[order[q], j] = np.sqrt(best[j])
        i = starts[own + 1]
    return out


def knn_distances(P: np.ndarray, k: int, cell: float) -> np.ndarray:
    """Distances (n, k), ascending, from each point of P (n, 3) to its k nearest other points
    (inf where fewer than k others exist). `cell` (same units as P) is the search grid's cell:
    about the distance of the k-th neighbour is fastest. Equal to
    `cKDTree(P).query(P, k + 1)[0][:, 1:]` for points without duplicates."""
    P = np.ascontiguousarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"knn_distances needs (n, 3) points, got shape {P.shape}")
    if len(P) == 0 or k <= 0:
        return np.zeros((len(P), max(k, 0)))
    if not np.isfinite(P).all():
        raise ValueError("knn_distances got non-finite points")
    lo, hi = _bounds(P)
    cell = float(cell)
    while np.prod(np.floor((hi - lo) / cell) + 1) > _MAX_CELLS:
        cell *= 2.0  # a cloud spread far apart: coarser cells keep the table small (still exact)
    keys, dims, flat = _grid_keys(P, lo, cell)
    order, starts = _cell_table(flat, int(np.prod(dims)))
    return _knn_kernel(P, order, keys, lo, dims, starts, int(k), cell)
