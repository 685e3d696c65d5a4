"""The compiled (numba) perception kernels give exactly what their plain numpy definitions give,
and the segmenters mark only pixels with depth (fusion relies on it)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from core.data.polyline import cumulative_arc_length, points_at


def _direction(pts: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Unit vector between the points at arc lengths t0 and t1 (clamped), by core.data.polyline."""
    s = cumulative_arc_length(pts)
    if s[-1] <= 0:
        return np.zeros(2)
    v = points_at(pts[:, :2], min(t1, s[-1]), s) - points_at(pts[:, :2], t0, s)
    n = np.linalg.norm(v)
    return v / n if n > 0 else np.zeros(2)


def _paths(rng: np.random.Generator, n: int):
    for i in range(n):
        k = int(rng.integers(2, 200))
        pts = np.cumsum(rng.normal(0, 1, (k, 2)), axis=0) * rng.uniform(0.01, 2.0)
        if i % 5 == 0:
            pts[: k // 2] = pts[0]  # a run of repeated points (zero-length segments)
        yield pts


def test_branch_direction_and_end_tangent_match_the_polyline_definition():
    from core.perception.crossings import branch_direction
    from core.perception.ordering import end_tangent

    rng = np.random.default_rng(0)
    for pts in _paths(rng, 600):
        w = float(rng.uniform(1, 20))
        L = cumulative_arc_length(pts)[-1]
        want = _direction(pts, min(0.5 * w, 0.3 * L), 2.5 * w)
        np.testing.assert_array_equal(branch_direction(pts, w), want)
        np.testing.assert_array_equal(end_tangent(pts, False, 2 * w), _direction(pts, 0, 2 * w))
        np.testing.assert_array_equal(
            end_tangent(pts, True, 2 * w), -_direction(pts[::-1], 0, 2 * w) + 0.0
        )


def test_voxel_downsample_matches_bincount_means():
    from core.perception.fusion import voxel_downsample

    rng = np.random.default_rng(1)
    P = rng.uniform(-0.05, 0.05, (5000, 3))
    C, F = rng.uniform(0, 1, (5000, 3)), rng.uniform(1e-4, 1e-3, 5000)
    keys = np.floor(P / 0.004).astype(np.int64)
    _, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    cnt = np.bincount(inv).astype(float)[:, None]
    mean = np.stack([np.bincount(inv, P[:, k]) for k in range(3)], 1) / cnt
    col = np.stack([np.bincount(inv, C[:, k]) for k in range(3)], 1) / cnt
    fmin = np.full(len(first), np.inf)
    np.minimum.at(fmin, inv, F)
    Pv, Cv, Fv = voxel_downsample(P, C, F, 0.004)
    np.testing.assert_array_equal(Pv, mean)  # np.unique sorts voxels as the grid order does
    np.testing.assert_array_equal(Cv, col)
    np.testing.assert_array_equal(Fv, fmin)


def test_rasterise_splats_sparse_samples_as_discs():
    from core.perception.centerline import _K3, rasterise

    rng = np.random.default_rng(2)
    cell = 0.001
    dense = np.column_stack([rng.uniform(0, 0.03, 3000), rng.uniform(0, 0.01, 3000)])
    sparse = np.column_stack([rng.uniform(0.05, 0.09, 40), rng.uniform(0.0, 0.04, 40)])
    uv = np.concatenate([dense, sparse])
    uvh = np.column_stack([uv, rng.uniform(0, 0.01, len(uv))])
    F = np.r_[np.full(len(dense), 0.004), rng.uniform(0.001, 0.008, len(sparse))]
    r = rasterise(uvh, cell, footprint=F)
    # the definition: discs of radius k drawn where the 5x5 box around a sample is < 45 % full
    x = np.floor((uvh[:, 0] - r.u0) / cell).astype(int)
    y = np.floor((uvh[:, 1] - r.v0) / cell).astype(int)
    occ = np.zeros(r.occupancy.shape, bool)
    occ[y, x] = True
    box = cv2.blur(occ.astype(np.float32), (5, 5), borderType=cv2.BORDER_REFLECT)
    k = np.clip(np.rint(0.5 * F / cell - 0.5), 0, 3).astype(int)
    want = occ.copy()
    for i in np.nonzero((box[y, x] < 0.45) & (k > 0))[0]:
        cv2.circle(want.view(np.uint8), (int(x[i]), int(y[i])), int(k[i]), 1, -1)
    padded = np.pad(want, 2).view(np.uint8)
    want = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, _K3, borderValue=0)[2:-2, 2:-2] > 0
    np.testing.assert_array_equal(r.occupancy, want)
    mean = np.full(occ.shape, np.nan)
    tot = np.bincount(y * occ.shape[1] + x, uvh[:, 2], occ.size).reshape(occ.shape)
    cnt = np.bincount(y * occ.shape[1] + x, minlength=occ.size).reshape(occ.shape)
    mean[cnt > 0] = tot[cnt > 0] / cnt[cnt > 0]
    np.testing.assert_array_equal(r.height, mean)


def test_height_max_is_the_max_over_seen_cells_in_reach():
    from core.perception.centerline import Raster

    rng = np.random.default_rng(3)
    h = rng.uniform(0, 0.02, (40, 60))
    h[rng.uniform(size=h.shape) < 0.6] = np.nan
    h[10:20, 10:20] = np.nan  # a patch with nothing seen in reach of its centre
    r = Raster(occupancy=np.isfinite(h), height=h, u0=0.0, v0=0.0, cell=0.001)
    for radius in (1, 2):
        pad = np.pad(h.astype(np.float32), radius, mode="edge")
        win = np.lib.stride_tricks.sliding_window_view(pad, (2 * radius + 1,) * 2)
        seen = np.isfinite(win).any(axis=(2, 3))
        want = np.full(h.shape, np.nan)
        want[seen] = np.nanmax(win[seen], axis=(1, 2)).astype(np.float64)
        np.testing.assert_array_equal(r.height_max(radius), want)
    assert np.isnan(r.height_max(1)[15, 15])


@pytest.mark.parametrize("name", ["plane", "mask"])
def test_segmenters_mark_only_pixels_with_depth(snapshots, tmp_path, name):
    import shutil

    from core.data.snapshot import read_snapshot
    from core.perception.fusion import fit_table_plane, load_views
    from core.perception.segmentation import make_segmenter

    d = tmp_path / "holes"
    shutil.copytree(snapshots["overhand"], d)
    snap = read_snapshot(d)
    views, _ = load_views(snap)
    for v in views:  # knock out depth on a band across the rope, as a sensor drop-out would
        v.depth[:, v.depth.shape[1] // 3 : v.depth.shape[1] // 2] = 0
        v.__dict__.pop("valid", None)
    plane = fit_table_plane(views, snap.up)
    masks = make_segmenter(name, snap).segment(snap, views, plane)
    assert sum(int(m.sum()) for m in masks.values()) > 500
    for v in views:
        assert not np.any(masks[v.name] & ~v.valid)


def test_scan_finds_every_rope_pixel_near_the_rope_and_drops_far_specks():
    """The segmentation scan looks at full resolution only next to where its 4 px grid saw
    rope: every pixel of a rope strip (and its low edge) is a candidate, as the plain height
    test says, while a 2x2 speck far from the rope, missed by the grid, is left out."""
    from core.perception.fusion import View, _rays
    from core.perception.segmentation import _scan_view

    H, W = 480, 640
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down on the table z = 0
    T[2, 3] = 0.5
    depth = np.full((H, W), 0.5, np.float32)
    depth[201:213, 101:501] = 0.49  # a rope strip 10 mm high
    depth[200, 101:501] = 0.4985  # its low edge, 1.5 mm high: a candidate, not rope-high
    depth[51:53, 601:603] = 0.49  # a speck between the grid's rows and columns
    rgb = np.full((H, W, 3), 120, np.uint8)
    v = View("cam", K, T, depth, rgb, _rays((H, W), tuple(K.ravel())))
    row, col, off = v.height_terms(np.array([0.0, 0.0, 1.0]), 0.0)
    h = v.heights(np.array([0.0, 0.0, 1.0]), 0.0)
    lim = [np.float32(x) for x in (0.001, 0.1, 0.0005, 0.003)]  # h_low, h_max, table, rope
    idx, hgt, tab, rope = _scan_view(depth, rgb, row, col, off, *lim)
    want = np.zeros((H, W), bool)
    want[200:213, 101:501] = True
    assert np.array_equal(np.sort(idx), np.flatnonzero(want & (h > lim[0]) & (h < lim[1])))
    np.testing.assert_array_equal(hgt, h.reshape(-1)[idx])
    assert len(rope) == 6 * 200  # the strip's rope-high pixels on the 2 px grid
    table = (np.abs(h) < lim[2])[::4, ::4]
    assert len(tab) == (int(table.sum()) + 3) // 4  # every 4th table pixel of the 4 px grid


def test_table_plane_is_found_past_clutter_from_a_subsample():
    """RANSAC runs on ~ransac_points grid points only: with a third of the view covered by a
    raised block and a tilted plate (grippers, a box), the table is still the plane found, and
    the inlier fraction counts every grid point near it."""
    from core.perception.fusion import View, _rays, fit_table_plane

    H, W = 480, 640
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down on the table z = 0
    T[2, 3] = 0.5
    rng = np.random.default_rng(4)
    depth = (0.5 + rng.normal(0, 3e-4, (H, W))).astype(np.float32)
    depth[:, :130] = 0.42  # a block 8 cm high over a fifth of the view
    depth[300:, 400:] = np.linspace(0.40, 0.48, 240, dtype=np.float32)[None, :]  # a tilted plate
    table = np.ones((H, W), bool)
    table[:, :130] = False
    table[300:, 400:] = False
    rgb = np.zeros((H, W, 3), np.uint8)
    v = View("cam", K, T, depth, rgb, _rays((H, W), tuple(K.ravel())))
    plane = fit_table_plane([v], up=np.array([0.0, 0.0, 1.0]), ransac_points=500)
    assert plane.normal @ [0, 0, 1] > 0.9999 and abs(plane.d) < 5e-4
    assert abs(plane.inlier_fraction - table[::12, ::12].mean()) < 0.02
