"""Fusion back-projects a snapshot whose depth images were computed in the test by the pinhole
formula (tests/pinhole_truth.py), so an error it shared with the renderer would still show."""

from __future__ import annotations

import numpy as np

from tests.pinhole_truth import BOX, H, K, W, camera_pose, pixel_rays, truth_images


def test_fusion_lifts_pinhole_depth_to_the_true_points(tmp_path) -> None:
    from core.data.snapshot import CameraInfo, read_snapshot, write_snapshot
    from core.perception.fusion import fit_table_plane, load_views

    T = camera_pose()
    depth, top, side, table = truth_images(T)
    origin, rays = pixel_rays(T)
    truth = origin + depth[..., None] * rays  # the surface point each pixel sees
    rgb = np.where(top[..., None], [40, 200, 40], [160, 130, 100]).astype(np.uint8)
    cam = CameraInfo("cam0", W, H, K, T, 1000.0)
    write_snapshot(tmp_path / "snap", [cam], {"cam0": rgb}, {"cam0": depth}, {"cam0": top})
    (view,), warnings = load_views(read_snapshot(tmp_path / "snap"))
    assert warnings == []
    valid = view.depth > 0
    assert valid.all()
    pts = view.points(valid).reshape(H, W, 3)
    # depth.png stores millimetres: each point moves at most half a millimetre along its ray
    err = np.linalg.norm(pts - truth, axis=-1)
    assert err.max() < 0.5e-3 * np.linalg.norm(rays, axis=-1).max() + 1e-6, err.max()
    lo, hi, h = BOX
    assert np.abs(pts[top][:, 2] - h).max() < 1e-3
    assert np.all((pts[top][:, :2] > lo - 1e-3) & (pts[top][:, :2] < hi + 1e-3))
    assert np.abs(pts[table][:, 2]).max() < 1e-3
    plane = fit_table_plane([view], stride=2)
    assert abs(plane.normal @ [0, 0, 1]) > 0.9999 and abs(plane.d) < 1e-3
    # View.project inverts the lift: each true point projects back onto its own pixel
    uv, z = view.project(truth[table | top])
    j, i = np.meshgrid(np.arange(W), np.arange(H))
    np.testing.assert_allclose(uv, np.stack([j, i], -1)[table | top], atol=1e-6)
    np.testing.assert_allclose(z, depth[table | top], atol=1e-9)
