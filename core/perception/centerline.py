"""Centerline stage: rope points -> table-plane raster -> medial-axis skeleton graph.

The rope lies on the table, so its centerline is found in 2D: points are projected into the
fitted table plane, rasterised (occupancy and top height per cell), cleaned, thinned with
scikit-image and traced into a graph of ends and junctions with spurs pruned.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from core.perception.errors import PerceptionError
from core.perception.graph import Graph, skeleton_graph

_K3 = np.ones((3, 3), np.uint8)


def distance_px(mask: np.ndarray) -> np.ndarray:
    """Distance (px, float32) of every mask pixel to the nearest background pixel or the image
    border (OpenCV's 5x5 chamfer approximation of the Euclidean distance: within ~2 %)."""
    m = np.pad(np.asarray(mask, np.uint8), 1)
    return cv2.distanceTransform(m, cv2.DIST_L2, 5)[1:-1, 1:-1]


def local_width(dt: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Footprint width (px) at points (x, y): twice their distance to the background."""
    xy = np.rint(np.asarray(pts)).astype(int)
    h, w = dt.shape
    return 2.0 * dt[np.clip(xy[:, 1], 0, h - 1), np.clip(xy[:, 0], 0, w - 1)]


def rope_width_px(mask: np.ndarray, dt: np.ndarray | None = None) -> float:
    """Typical rope width in pixels: twice the median distance to the background along the
    medial ridge (local maxima of the distance transform), leaving out the ridge where strands
    merge (more than 1.3x the lower quartile)."""
    m = np.asarray(mask, bool)
    if not m.any():
        return 0.0
    dt = distance_px(m) if dt is None else dt
    ridge = m & (dt >= cv2.dilate(dt, _K3)) & (dt >= 1.0)
    vals = dt[ridge]
    if vals.size == 0:
        return float(2 * dt.max())
    # ridges inside merged strands (crossings, contact) run wider: keep the single-rope mode
    vals = vals[vals <= 1.3 * np.percentile(vals, 25)]
    return float(max(2.0 * np.median(vals) - 1.0, 1.0))


def _blobs(m: np.ndarray) -> tuple[tuple, np.ndarray]:
    """Outer contours of the 8-connected components of m and their pixel counts (contour
    area plus half the perimeter: exact for pixel blobs up to the corners)."""
    cs, _ = cv2.findContours(m.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    px = np.array([cv2.contourArea(c) + 0.5 * len(c) + 1.0 for c in cs], float)
    return cs, px


def _holes(m: np.ndarray) -> tuple[tuple, np.ndarray]:
    """The holes of m (background not connected to the image border) as contours + sizes."""
    inv = np.pad((~m).view(np.uint8), 1, constant_values=1)
    cv2.floodFill(inv, None, (0, 0), 2, flags=4)  # the outer background, border-connected
    return _blobs(inv[1:-1, 1:-1] == 1)


def _fill(m: np.ndarray, contours: tuple, sel: np.ndarray, value: int) -> np.ndarray:
    """m with the selected contours' insides set to value (returns a new array)."""
    pick = [c for c, k in zip(contours, sel, strict=True) if k]
    if not pick:
        return m
    out = m.astype(np.uint8)
    cv2.drawContours(out, pick, -1, value, thickness=cv2.FILLED)
    return out > 0


def _holes_smaller_than(m: np.ndarray, area: float) -> np.ndarray:
    """Background components not touching the border (holes) with fewer than `area` pixels."""
    cs, px = _holes(m)
    return _fill(np.zeros_like(m), cs, px < area, 1) & ~m


def clean_mask(mask: np.ndarray, width: float | None = None) -> tuple[np.ndarray, float]:
    """Binary mask -> mask without specks and small holes; returns it and the rope width (px).

    Holes smaller than about half a rope width squared are segmentation noise; larger holes are
    real loops of the rope and stay open. Gaps between ropes lying side by side are not closed.
    Works on contours (OpenCV) rather than labelled images: cost follows the outlines.
    """
    m = np.asarray(mask) != 0
    # pinholes and single-pixel specks first, so they do not shrink the width estimate
    holes, hole_px = _holes(m)
    m = _fill(m, holes, hole_px < 3, 1)
    u = m.view(np.uint8)
    k2 = np.ones((2, 2), np.uint8)
    opened = cv2.dilate(cv2.erode(u, k2), k2, anchor=(0, 0))
    m = (opened > 0) | (m & (cv2.erode(u, _K3, borderValue=0) > 0))
    if width is None:
        width = rope_width_px(m)
    # the holes of the input (the speck opening above only makes them larger)
    m = _fill(m, holes, hole_px < max(4.0, 0.5 * width * width), 1)
    blobs, blob_px = _blobs(m)
    m = _fill(m, blobs, blob_px < max(4.0, 1.5 * width * width), 0)
    if width >= 4:  # smooth ragged edges a little without bridging a gap between ropes
        m = cv2.morphologyEx(m.view(np.uint8), cv2.MORPH_OPEN, _K3) > 0
    return m, float(width)


def mask_graph(mask: np.ndarray, width: float, dt: np.ndarray | None = None) -> Graph:
    """Medial-axis skeleton of a cleaned mask, traced into a graph with spurs pruned.

    With `dt` (the mask's `distance_px`), short edges between junctions that run through a
    neck narrower than half a rope (two strands touching at a point) are dropped too."""
    from skimage.morphology import skeletonize

    from core.perception.graph import prune_spurs

    sk = skeletonize(np.pad(np.asarray(mask, bool), 1))[1:-1, 1:-1]
    spur, tiny = 1.2 * width + 2.0, 2.0 * width
    g = skeleton_graph(sk, spur_len=spur, min_component=tiny)
    if dt is not None:
        deg = g.degree()
        necks = [
            k
            for k, e in g.edges.items()
            if e.a != e.b
            and min(deg[e.a], deg[e.b]) >= 3
            and e.length < 1.5 * width
            and np.median(local_width(dt, e.pts)) < 0.5 * width
        ]
        if necks:
            for k in necks:
                g.remove_edge(k)
            prune_spurs(g, spur, tiny)
    return g


@dataclass
class PlaneFrame:
    """An orthonormal frame on the table: world = origin + u*e1 + v*e2 + h*normal."""

    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    normal: np.ndarray

    @classmethod
    def from_plane(cls, normal: np.ndarray, d: float) -> PlaneFrame:
        n = np.asarray(normal, float)
        n = n / np.linalg.norm(n)
        origin = -d * n
        ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = ref - (ref @ n) * n
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        return cls(origin, e1, e2, n)

    def to_plane(self, pts: np.ndarray) -> np.ndarray:
        """World (P, 3) -> (u, v, height) (P, 3)."""
        q = np.asarray(pts, float) - self.origin
        return np.stack([q @ self.e1, q @ self.e2, q @ self.normal], axis=1)

    def to_world(self, uvh: np.ndarray) -> np.ndarray:
        uvh = np.asarray(uvh, float)
        return (
            self.origin + uvh[:, :1] * self.e1 + uvh[:, 1:2] * self.e2 + uvh[:, 2:3] * self.normal
        )


@dataclass
class Raster:
    """Rope occupancy and top height (metres above the table) on a grid of `cell` metres."""

    occupancy: np.ndarray
    height: np.ndarray
    u0: float
    v0: float
    cell: float

    def to_uv(self, xy: np.ndarray) -> np.ndarray:
        """Raster (x, y) = (column, row) -> plane (u, v)."""
        xy = np.asarray(xy, float)
        return np.stack(
            [self.u0 + (xy[:, 0] + 0.5) * self.cell, self.v0 + (xy[:, 1] + 0.5) * self.cell], 1
        )

    def to_xy(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, float)
        return np.stack(
            [(uv[:, 0] - self.u0) / self.cell - 0.5, (uv[:, 1] - self.v0) / self.cell - 0.5], 1
        )

    def height_at(self, xy: np.ndarray, radius: int = 1) -> np.ndarray:
        """Top height near raster points (max over a (2r+1)^2 window; NaN where nothing seen)."""
        return _sample(self.height_max(radius), np.asarray(xy, dtype=np.float64))

    def height_max(self, radius: int = 1) -> np.ndarray:
        key = ("_hm", radius)
        cache = self.__dict__.setdefault("_cache", {})
        if key not in cache:
            k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
            hm = cv2.dilate(_seen32(self.height), k, borderType=cv2.BORDER_REPLICATE)
            cache[key] = _unseen_nan(hm)
        return cache[key]


@njit(cache=True, nogil=True)
def _seen32(height):
    """height as float32 with -inf where nothing was seen (NaN): what a max filter can take."""
    out = np.empty(height.shape, np.float32)
    for r in range(height.shape[0]):
        for c in range(height.shape[1]):
            v = height[r, c]
            out[r, c] = -np.inf if np.isnan(v) else np.float32(v)
    return out


@njit(cache=True, nogil=True)
def _unseen_nan(hm):
    """float32 heights -> float64 with NaN where no cell in reach was seen (-inf)."""
    out = np.empty(hm.shape, np.float64)
    for r in range(hm.shape[0]):
        for c in range(hm.shape[1]):
            v = hm[r, c]
            out[r, c] = np.nan if v == -np.inf else np.float64(v)
    return out


@njit(cache=True, nogil=True)
def _sample(grid, xy):
    """grid at the cells nearest to points (x, y) (rounded half to even), clamped inside."""
    h, w = grid.shape
    out = np.empty(len(xy), grid.dtype)
    for i in range(len(xy)):
        x = min(max(np.int64(np.rint(xy[i, 0])), 0), w - 1)
        y = min(max(np.int64(np.rint(xy[i, 1])), 0), h - 1)
        out[i] = grid[y, x]
    return out


@njit(cache=True, nogil=True)
def _mean_height(x, y, hz, h, w):
    """Mean of the heights hz of the samples in each cell (NaN where none; summed in sample
    order) and which cells have any."""
    height = np.zeros((h, w))
    count = np.zeros((h, w), np.int32)
    for i in range(len(x)):
        height[y[i], x[i]] += hz[i]
        count[y[i], x[i]] += 1
    occ = np.empty((h, w), np.bool_)
    for r in range(h):
        for c in range(w):
            n = count[r, c]
            occ[r, c] = n > 0
            height[r, c] = height[r, c] / n if n > 0 else np.nan
    return height, occ


@njit(cache=True, nogil=True)
def _splat(occ, x, y, k):
    """Occupancy with a disc of radius k[i] cells drawn at each sample (x[i], y[i]) whose 5x5
    neighbourhood is sparse (fewer than 45 % of its cells occupied, read before drawing)."""
    h, w = occ.shape
    out = occ.copy()
    for i in range(len(x)):
        r = k[i]
        if r <= 0:
            continue
        n = 0
        for dy in range(-2, 3):
            for dx in range(-2, 3):
                # reflected at the border, as a box filter would (the margin keeps it inside)
                yy, xx = y[i] + dy, x[i] + dx
                yy = -yy - 1 if yy < 0 else (2 * h - yy - 1 if yy >= h else yy)
                xx = -xx - 1 if xx < 0 else (2 * w - xx - 1 if xx >= w else xx)
                n += occ[yy, xx]
        if n >= 11.25:  # 0.45 x 25
            continue
        for dy in range(-r, r + 1):
            for dx in range(-r, r + 1):
                yy, xx = y[i] + dy, x[i] + dx
                if dx * dx + dy * dy <= r * r and 0 <= yy < h and 0 <= xx < w:
                    out[yy, xx] = True
    return out


def rasterise(
    uvh: np.ndarray, cell: float, footprint: np.ndarray | None = None, margin_cells: int = 6
) -> Raster:
    """Rasterise rope points (u, v, height) into occupancy + mean height per cell.

    Each point covers about one camera pixel (`footprint`, metres); points seen from far away
    are sparser than the cells, so where samples are sparse they are splatted as discs of their
    footprint's size (not where they are dense: that would close gaps between strands).
    """
    if len(uvh) == 0:
        raise PerceptionError("centerline", "no rope points to rasterise")
    u0 = float(uvh[:, 0].min()) - margin_cells * cell
    v0 = float(uvh[:, 1].min()) - margin_cells * cell
    x = np.floor((uvh[:, 0] - u0) / cell).astype(np.int64)
    y = np.floor((uvh[:, 1] - v0) / cell).astype(np.int64)
    w = int(x.max()) + margin_cells + 1
    h = int(y.max()) + margin_cells + 1
    if w * h > 4000 * 4000:
        raise PerceptionError(
            "centerline",
            f"rope points span {w * cell:.2f} x {h * cell:.2f} m: far too large for one rope "
            "(segmentation picked up more than the rope?)",
        )
    height, occ = _mean_height(x, y, np.ascontiguousarray(uvh[:, 2], np.float64), h, w)
    if footprint is not None:
        # splat only where the samples are sparse: dense areas keep the gaps between strands
        k = np.clip(np.rint(0.5 * np.asarray(footprint) / cell - 0.5), 0, 3).astype(np.int64)
        occ = _splat(occ, x, y, k)
    # close the gaps between sparse samples (about one voxel) without merging separate strands
    padded = np.pad(occ, 2).view(np.uint8)
    occ = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, _K3, borderValue=0)[2:-2, 2:-2] > 0
    return Raster(occupancy=occ, height=height, u0=u0, v0=v0, cell=cell)
