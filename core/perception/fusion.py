"""Fusion stage: back-project every RGB-D view into the world, fit the table plane, fuse the rope.

Each view's depth is lifted with its K and T_world_cam; the table is the dominant plane found by
RANSAC (open3d) on a subsample of all views; rope points from all views are fused into one
cloud, voxel-downsampled, and cleaned of outliers.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numba import njit

from core.perception.errors import PerceptionError


@dataclass
class View:
    """One camera's images with its geometry; `rays` are camera-frame directions with z = 1."""

    name: str
    K: np.ndarray
    T_world_cam: np.ndarray
    depth: np.ndarray  # (H, W) metres, 0 = none
    rgb: np.ndarray  # (H, W, 3) uint8
    rays: np.ndarray  # (H, W, 3)

    @cached_property
    def valid(self) -> np.ndarray:
        """(H, W) bool: pixels with a depth measurement."""
        return self.depth > 0

    @staticmethod
    def flat(sel: np.ndarray) -> np.ndarray:
        """Flat pixel indices of a boolean (H, W) selection (an index array passes through)."""
        return np.flatnonzero(sel) if sel.dtype == bool else sel

    def points(self, sel: np.ndarray) -> np.ndarray:
        """World points (P, 3) of the selected pixels (boolean (H, W) mask or flat indices)."""
        idx = self.flat(sel)
        p_cam = self.rays.reshape(-1, 3)[idx].astype(np.float64)
        p_cam *= self.depth.reshape(-1)[idx][:, None]
        R, t = self.T_world_cam[:3, :3], self.T_world_cam[:3, 3]
        return p_cam @ R.T + t

    def footprints(self, sel: np.ndarray, normal: np.ndarray | None = None) -> np.ndarray:
        """Size (metres) of one pixel at each selected pixel: depth / focal length, stretched by
        1 / cos(view angle) on a surface with `normal` (a grazing view spreads a pixel out)."""
        idx = self.flat(sel)
        f = self.depth.reshape(-1)[idx].astype(np.float64) / float(
            0.5 * (self.K[0, 0] + self.K[1, 1])
        )
        if normal is not None:
            r = self.rays.reshape(-1, 3)[idx]
            n_cam = self.T_world_cam[:3, :3].T @ np.asarray(normal, float)
            cos = np.abs(r @ n_cam) / np.linalg.norm(r, axis=1)
            f = f / np.maximum(cos, 0.2)
        return f

    def colours(self, sel: np.ndarray) -> np.ndarray:
        return self.rgb.reshape(-1, 3)[self.flat(sel)].astype(np.float64) / 255.0

    def samples(self, idx: np.ndarray, normal: np.ndarray) -> tuple[np.ndarray, ...]:
        """`points`, `colours` and `footprints` (on a surface with `normal`) of the pixels at
        flat indices idx, in one pass."""
        R, t = self.T_world_cam[:3, :3], self.T_world_cam[:3, 3]
        n_cam = R.T @ np.asarray(normal, float)
        f = float(0.5 * (self.K[0, 0] + self.K[1, 1]))
        return _samples(
            np.asarray(idx, np.int64),
            self.depth.reshape(-1),
            self.rays.reshape(-1, 3),
            self.rgb.reshape(-1, 3),
            np.ascontiguousarray(R),
            np.ascontiguousarray(t),
            n_cam,
            f,
        )

    def height_terms(
        self, normal: np.ndarray, d: float
    ) -> tuple[np.ndarray, np.ndarray, np.float32]:
        """(row, col, offset), float32: a pixel's height above the plane n.x + d = 0 is
        depth * (row[y] + col[x]) + offset (rays are (x(col), y(row), 1), so their dot with
        the normal in the camera frame is a sum of a row and a column term)."""
        R, t = self.T_world_cam[:3, :3], self.T_world_cam[:3, 3]
        n_cam = (R.T @ normal).astype(np.float32)
        col = self.rays[0, :, 0] * n_cam[0]
        row = self.rays[:, 0, 1] * n_cam[1] + n_cam[2]
        return row, col, np.float32(normal @ t + d)

    def heights(self, normal: np.ndarray, d: float, step: int = 1) -> np.ndarray:
        """Signed height above the plane n.x + d = 0 of every `step`-th pixel in both
        directions (NaN where no depth)."""
        row, col, off = self.height_terms(normal, d)
        depth = self.depth[::step, ::step]
        h = depth * (row[::step, None] + col[None, ::step]) + off
        return np.where(depth > 0, h, np.float32(np.nan))

    def project(self, pts_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points -> pixel (x, y) and depth along the optical axis."""
        T = np.linalg.inv(self.T_world_cam)
        p = pts_world @ T[:3, :3].T + T[:3, 3]
        z = p[:, 2]
        uv = (p @ self.K.T)[:, :2] / np.where(np.abs(z) > 1e-9, z, 1e-9)[:, None]
        return uv, z


@njit(cache=True, nogil=True)
def _samples(idx, depth, rays, rgb, R, t, n_cam, f):
    """World points, colours (0-1) and footprints of the pixels at flat indices idx (what
    View.points, View.colours and View.footprints compute, per pixel)."""
    n = len(idx)
    P = np.empty((n, 3))
    C = np.empty((n, 3))
    F = np.empty(n)
    for j in range(n):
        i = idx[j]
        z = np.float64(depth[i])
        rx, ry, rz = rays[i, 0], rays[i, 1], rays[i, 2]
        x, y, w = np.float64(rx) * z, np.float64(ry) * z, np.float64(rz) * z
        for k in range(3):
            P[j, k] = R[k, 0] * x + R[k, 1] * y + R[k, 2] * w + t[k]
            C[j, k] = rgb[i, k] / 255.0
        cos = abs(rx * n_cam[0] + ry * n_cam[1] + rz * n_cam[2]) / np.sqrt(
            rx * rx + ry * ry + rz * rz
        )
        F[j] = z / f / max(cos, 0.2)
    return P, C, F


@dataclass
class Plane:
    """The table plane n.x + d = 0 with n pointing up (towards the cameras)."""

    normal: np.ndarray
    d: float
    inlier_fraction: float
    noise: float  # robust std of table points about the plane [m]


@lru_cache(maxsize=16)
def _rays(shape: tuple[int, int], K: tuple[float, ...]) -> np.ndarray:
    """Camera-frame ray directions (H, W, 3), z = 1, for intrinsics K (cached: reused per view)."""
    H, W = shape
    fx, cx, fy, cy = K[0], K[2], K[4], K[5]
    rays = np.empty((H, W, 3), np.float32)
    rays[..., 0] = ((np.arange(W, dtype=np.float32) - cx) / fx)[None, :]
    rays[..., 1] = ((np.arange(H, dtype=np.float32) - cy) / fy)[:, None]
    rays[..., 2] = 1.0
    rays.flags.writeable = False
    return rays


def load_views(snap) -> tuple[list[View], list[str]]:
    """Views with usable depth; views whose depth is all zero are dropped with a warning."""
    views, warnings = [], []
    for cam in snap.cameras:
        depth = np.asarray(snap.depth(cam.name), dtype=np.float32)
        if not depth.size or depth.max() <= 0:  # (no NaN: decoded from 16-bit PNG)
            warnings.append(f"camera {cam.name}: depth.png is all zero (no measurement); skipped")
            continue
        K = np.asarray(cam.K, dtype=np.float64)
        rays = _rays(depth.shape, tuple(K.ravel().tolist()))
        views.append(
            View(cam.name, K, np.asarray(cam.T_world_cam, float), depth, snap.rgb(cam.name), rays)
        )
    if not views:
        raise PerceptionError(
            "fusion", "depth is all zero in every view: nothing to reconstruct", str(snap.path)
        )
    return views, warnings


def fit_table_plane(
    views: list[View],
    up: np.ndarray | None = None,
    stride: int = 12,
    voxel: float = 0.004,
    threshold: float = 0.003,
    min_fraction: float = 0.2,
    ransac_points: int = 2000,
) -> Plane:
    """RANSAC (open3d) the dominant plane of all views' pixels on a `stride` grid (voxel-thinned
    when many; RANSAC itself on about `ransac_points` of them), refined by least squares on the
    points near it."""
    import open3d as o3d

    pts = []
    for v in views:
        H, W = v.depth.shape
        grid = (np.arange(0, H, stride)[:, None] * W + np.arange(0, W, stride)[None, :]).ravel()
        pts.append(v.points(grid[v.depth.reshape(-1)[grid] > 0]))
    Q = np.concatenate(pts)
    if len(Q) < 100:
        raise PerceptionError("fusion", f"only {len(Q)} depth points: too few to find a table")
    if voxel > 0 and len(Q) > 40000:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(Q)).voxel_down_sample(voxel)
        Q = np.asarray(pc.points)
    # RANSAC's cost follows the points (not its iterations): it runs on ~ransac_points of
    # them, evenly spread; the inliers and the refinement below use them all
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(Q[:: max(len(Q) // ransac_points, 1)]))
    o3d.utility.random.seed(0)
    model, _ = pc.segment_plane(distance_threshold=threshold, ransac_n=3, num_iterations=300)
    n = np.asarray(model[:3], float)
    d = float(model[3])
    scale = np.linalg.norm(n)
    n, d = n / scale, d / scale
    inl = np.abs(Q @ n + d) < threshold
    frac = float(inl.mean())
    if frac < min_fraction:
        raise PerceptionError(
            "fusion",
            f"no table plane found: the largest plane holds only {100 * frac:.0f}% of the points "
            f"(need {100 * min_fraction:.0f}%)",
        )
    # least-squares refinement on points near the plane
    near = Q[inl]
    c = near.mean(axis=0)
    _, _, vt = np.linalg.svd(near - c, full_matrices=False)
    n2 = vt[2]
    if n2 @ n < 0:
        n2 = -n2
    n, d = n2, float(-n2 @ c)
    ref = np.asarray(up, float) if up is not None else None
    if ref is None or not np.any(ref):
        cams = np.array([v.T_world_cam[:3, 3] for v in views])
        ref = cams.mean(axis=0) - c
    if n @ ref < 0:
        n, d = -n, -d
    res = near @ n + d
    noise = float(1.4826 * np.median(np.abs(res - np.median(res))))
    return Plane(normal=n, d=d, inlier_fraction=float(frac), noise=max(noise, 2e-4))


@njit(cache=True, nogil=True)
def _voxel_keys(P, voxel):
    """Each point's voxel as one integer, in (x, y, z) grid order."""
    n = len(P)
    keys = np.empty((n, 3), np.int64)
    lo = np.full(3, np.iinfo(np.int64).max)
    hi = np.full(3, np.iinfo(np.int64).min)
    for i in range(n):
        for k in range(3):
            v = np.int64(np.floor(P[i, k] / voxel))
            keys[i, k] = v
            lo[k] = min(lo[k], v)
            hi[k] = max(hi[k], v)
    d1, d2 = hi[1] - lo[1] + 1, hi[2] - lo[2] + 1
    flat = np.empty(n, np.int64)
    for i in range(n):
        flat[i] = ((keys[i, 0] - lo[0]) * d1 + keys[i, 1] - lo[1]) * d2 + keys[i, 2] - lo[2]
    return flat


@njit(cache=True, nogil=True)
def _voxel_means(inv, n, P, C, F):
    """Per voxel (`inv`: each point's voxel, of n): mean point and colour, smallest footprint;
    sums run in point order (what numpy's bincount gives)."""
    Ps = np.zeros((n, 3))
    Cs = np.zeros((n, 3))
    cnt = np.zeros(n)
    Fm = np.full(n, np.inf)
    for i in range(len(inv)):
        v = inv[i]
        for k in range(3):
            Ps[v, k] += P[i, k]
            Cs[v, k] += C[i, k]
        cnt[v] += 1.0
        Fm[v] = min(Fm[v], F[i])
    for v in range(n):
        for k in range(3):
            Ps[v, k] /= cnt[v]
            Cs[v, k] /= cnt[v]
    return Ps, Cs, Fm


def voxel_downsample(
    P: np.ndarray, C: np.ndarray, F: np.ndarray, voxel: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Average points and colours per voxel; keep the smallest pixel footprint of each voxel.
    Voxels come out in the order of their (x, y, z) grid index."""
    P, C, F = (np.ascontiguousarray(X, dtype=np.float64) for X in (P, C, F))
    inv, n = _voxel_index(_voxel_keys(P, float(voxel)))
    return _voxel_means(inv, n, P, C, F)


@njit(cache=True, nogil=True)
def _voxel_index(flat):
    """Each point's voxel numbered in ascending key order, and the number of voxels: a stable
    LSD radix sort of the non-negative keys (11-bit digits), then one pass over the runs."""
    n = len(flat)
    order = np.arange(n)
    tmp = np.empty(n, np.int64)
    top = flat.max() if n else 0
    shift = 0
    while n and (top >> shift) > 0:
        count = np.zeros(2049, np.int64)
        for i in range(n):
            count[((flat[order[i]] >> shift) & 2047) + 1] += 1
        for d in range(2048):
            count[d + 1] += count[d]
        for i in range(n):
            d = (flat[order[i]] >> shift) & 2047
            tmp[count[d]] = order[i]
            count[d] += 1
        order, tmp = tmp, order
        shift += 11
    inv = np.empty(n, np.int64)
    v = -1
    for i in range(n):
        if i == 0 or flat[order[i]] != flat[order[i - 1]]:
            v += 1
        inv[order[i]] = v
    return inv, v + 1


def fuse_points(
    points: list[np.ndarray],
    colours: list[np.ndarray],
    footprints: list[np.ndarray] | None = None,
    voxel: float = 0.0015,
    nb_neighbors: int = 8,
    std_ratio: float = 2.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fuse per-view rope points: voxel downsampling, then statistical outlier removal.

    `footprints` (metres per pixel at each point, depth / fx) ride along so that the raster can
    splat sparse far-away samples wide enough to stay connected. Returns points, colours and
    footprints.
    """
    P = np.concatenate(points) if points else np.zeros((0, 3))
    C = np.concatenate(colours) if colours else np.zeros((0, 3))
    if footprints is None:
        F = np.full(len(P), voxel)
    else:
        F = np.concatenate(footprints) if footprints else np.zeros(0)
    if len(P) == 0:
        return P, C, F
    P, C, F = voxel_downsample(P, C, F, voxel)
    if len(P) > nb_neighbors * 2:
        keep = statistical_inliers(P, F, nb_neighbors, std_ratio, cell=2.0 * voxel)
        P, C, F = P[keep], C[keep], F[keep]
    return P, C, F


def statistical_inliers(
    P: np.ndarray,
    F: np.ndarray,
    nb_neighbors: int = 12,
    std_ratio: float = 2.5,
    cell: float = 0.003,
) -> np.ndarray:
    """Statistical outlier test (mean distance to the k nearest neighbours above mean + r std),
    except that a point whose neighbours are no further than ~3 of its own pixel footprints is
    kept: far-away parts of the rope are sparse, not outliers. `cell`: the neighbour search's
    grid cell, about the k-th neighbour's distance (twice the fusion voxel)."""
    from core.perception.neighbours import knn_distances

    md = knn_distances(P, nb_neighbors, cell).mean(axis=1)
    thr = md.mean() + std_ratio * md.std()
    return (md <= thr) | (md <= 3.0 * F)
