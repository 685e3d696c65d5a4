"""Renderer geometry: known objects appear at the right pixels and depths; snapshot round-trip."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from core.synth.render import (
    Camera,
    SceneMesh,
    default_wrist_cameras,
    intrinsics,
    look_at,
    render_snapshot,
    render_views,
    rope_tube_mesh,
    table_mesh,
)


def _down_camera(height: float, w: int = 160, h: int = 120) -> Camera:
    return Camera(
        "top", w, h, intrinsics(w, h, 60.0), look_at((0, 0, height), (0, 0, 0), (0, 1, 0))
    )


def test_box_at_known_depth_and_pixels():
    cam = _down_camera(1.0)
    box = trimesh.creation.box((0.2, 0.1, 0.2))
    box.apply_translation((0.1, 0.05, 0.1))  # top face at z = 0.2, x in [0, 0.2], y in [0, 0.1]
    scene = [table_mesh(), SceneMesh.from_trimesh(box, (0.1, 0.8, 0.1), label="rope")]
    rgb, depth, mask = render_views(scene, [cam], np.random.default_rng(1), noise=True)["top"]
    assert rgb.shape == (120, 160, 3) and rgb.dtype == np.uint8
    assert depth.shape == (120, 160) and depth.dtype == np.float32
    # expected footprint of the box top: project its corners
    uv, z = cam.project(np.array([[0.0, 0.0, 0.2], [0.2, 0.1, 0.2]]))
    np.testing.assert_allclose(z, 0.8)
    u0, u1 = sorted(uv[:, 0])
    v0, v1 = sorted(uv[:, 1])
    uu, vv = np.meshgrid(np.arange(160), np.arange(120))  # OpenCV: pixel centres
    inside = (uu > u0 + 2) & (uu < u1 - 2) & (vv > v0 + 2) & (vv < v1 - 2)
    outside = (uu < u0 - 2) | (uu > u1 + 2) | (vv < v0 - 2) | (vv > v1 + 2)
    assert inside.sum() > 100
    assert mask[inside].all() and not mask[outside].any()
    d_in = depth[inside & (depth > 0)]
    assert len(d_in) > 0.9 * inside.sum()  # dropout is limited to edges and a few random pixels
    assert abs(np.median(d_in) - 0.8) < 0.002
    assert np.abs(d_in - 0.8).max() < 0.01  # noise sigma ~1.4 mm at 0.8 m
    # depth is quantised to mm
    np.testing.assert_allclose(d_in * 1000, np.round(d_in * 1000), atol=1e-3)
    # table around it at 1.0 m; green box differs in colour from the brown table
    d_out = depth[outside & (depth > 0)]
    assert abs(np.median(d_out) - 1.0) < 0.003
    assert rgb[inside][:, 1].mean() > rgb[outside][:, 1].mean() + 40


def test_cylinder_rope_silhouette_and_depth():
    cam = _down_camera(0.6)
    r = 0.01
    line = np.array([[-0.15, 0.02, r], [0.15, 0.02, r]])
    tube = rope_tube_mesh(line, r, sides=16)
    scene = [table_mesh(), SceneMesh.from_trimesh(tube, (0.9, 0.2, 0.2), label="rope")]
    rgb, depth, mask = render_views(scene, [cam], np.random.default_rng(2), noise=False)["top"]
    uv, _ = cam.project(np.array([[0.0, 0.02, r]]))
    u, v = int(uv[0, 0]), int(uv[0, 1])
    assert mask[v, u]
    # top of the tube is at z = 2r: depth 0.6 - 2r exactly without noise
    assert abs(depth[v, u] - (0.6 - 2 * r)) < 1e-3
    # silhouette width across the rope ~ 2r * f / depth pixels
    f = cam.K[0, 0]
    col = mask[:, u]
    expected = 2 * r * f / (0.6 - r)
    assert abs(col.sum() - expected) <= 2.0
    # far from the rope: table at 0.6 m, no mask
    assert not mask[v, 5] and not mask[:, :3].any()
    assert abs(depth[5, 5] - 0.6) < 1e-3


def test_depth_noise_grows_with_depth_squared():
    rng = np.random.default_rng(3)
    stds = []
    for hgt in (0.4, 1.2):
        cam = _down_camera(hgt, 80, 60)
        d = render_views([table_mesh()], [cam], rng, noise=True)["top"][1]
        centre = d[10:50, 10:70]
        stds.append(np.std(centre[centre > 0] - hgt))
    expected = (0.0004 + 0.0015 * 1.2**2) / (0.0004 + 0.0015 * 0.4**2)
    assert stds[1] / stds[0] == pytest.approx(expected, rel=0.35)


def test_rope_tube_is_closed_with_the_right_volume():
    s = np.linspace(0, np.pi, 60)
    line = np.stack([0.1 * np.cos(s), 0.1 * np.sin(s), np.full_like(s, 0.005)], 1)
    tube = rope_tube_mesh(line, 0.005, sides=24)
    assert tube.is_watertight
    length = np.pi * 0.1
    assert abs(tube.volume) == pytest.approx(np.pi * 0.005**2 * length, rel=0.05)
    with pytest.raises(ValueError, match="NaN"):
        rope_tube_mesh(np.array([[0, 0, 0], [np.nan, 0, 0]]), 0.01)


def test_default_wrist_cameras_look_at_workspace():
    cams = default_wrist_cameras(4)
    assert [c.name for c in cams] == ["cam0", "cam1", "cam2", "cam3"]
    for c in cams:
        assert (c.width, c.height) == (640, 480)
        R = c.T_world_cam[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert c.T_world_cam[2, 3] > 0.3  # above the table
        uv, z = c.project(np.zeros((1, 3)))
        np.testing.assert_allclose(uv[0], [320, 240], atol=1e-6)
        assert R[2, 1] < 0  # image y points down in the world (OpenCV: y down)
    positions = np.array([c.T_world_cam[:3, 3] for c in cams])
    assert len({tuple(np.round(p, 3)) for p in positions}) == 4


def test_snapshot_round_trip(tmp_path):
    from core.data.snapshot import read_snapshot

    cams = default_wrist_cameras(2, width=128, height=96)
    s = np.linspace(0, 1, 50)
    cl = np.stack([0.3 * s - 0.15, 0.05 * np.sin(6 * s), np.full_like(s, 0.005)], 1)
    out = render_snapshot(
        tmp_path / "snap", cl, 0.005, (0.2, 0.3, 0.9), cams, np.random.default_rng(4)
    )
    snap = read_snapshot(out)
    assert snap.camera_names == ["cam0", "cam1"]
    for c in cams:
        info = snap.camera(c.name)
        np.testing.assert_allclose(info.K, c.K)
        np.testing.assert_allclose(info.T_world_cam, c.T_world_cam)
        assert snap.rgb(c.name).shape == (96, 128, 3)
        d = snap.depth(c.name)
        m = snap.mask(c.name)
        assert m is not None and m.sum() > 20
        # rope pixels are nearer than the table seen by the centre pixel
        assert np.median(d[m & (d > 0)]) < np.linalg.norm(c.T_world_cam[:3, 3]) + 0.01
    again = Camera.from_dict(snap.camera("cam1").to_dict())
    np.testing.assert_allclose(again.T_world_cam, cams[1].T_world_cam)
    assert (again.width, again.height, again.depth_scale) == (128, 96, 1000.0)


def test_plain_trimesh_scenes_render():
    cam = _down_camera(0.5, 64, 48)
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    box.apply_translation((0, 0, 0.05))
    box.metadata["label"] = "rope"
    rgb, depth, mask = render_views([box], [cam], noise=False)["top"]
    assert mask[24, 32] and abs(depth[24, 32] - 0.4) < 1e-4
    assert depth[0, 0] == 0.0 and not mask[0, 0]  # nothing behind the box: no measurement
    with pytest.raises(TypeError, match="cannot render"):
        render_views([object()], [cam])


def test_render_matches_a_pinhole_written_here():
    """A tilted camera with non-square pixels and an off-centre principal point over a box on
    the table: the renderer's depth and mask equal what tests/pinhole_truth.py computes with
    its own projection (not the renderer's) for every pixel not on an edge."""
    from scipy.ndimage import binary_erosion

    from tests.pinhole_truth import BOX, H, K, W, camera_pose, project, truth_images

    T = camera_pose()
    depth, top, side, table = truth_images(T)
    assert top.sum() > 100 and side.sum() > 20 and table.sum() > 1000  # all three in view
    (lo, hi, h) = BOX
    box = trimesh.creation.box((hi[0] - lo[0], hi[1] - lo[1], h))
    box.apply_translation(((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, h / 2))
    scene = [table_mesh(), SceneMesh.from_trimesh(box, (0.1, 0.8, 0.1), label="rope")]
    rgb, d, mask = render_views(scene, [Camera("c", W, H, K, T)], noise=False)["c"]
    inner = binary_erosion(top) | binary_erosion(table)  # away from edges (no subpixel area)
    assert inner.sum() > 0.6 * (top.sum() + table.sum())
    err = np.abs(d - depth)[inner]
    assert err.max() < 1e-5, f"depth off by up to {1000 * err.max():.2f} mm"
    boxed = top | side  # every face of the box is labelled "rope"
    assert (mask == boxed)[binary_erosion(boxed) | binary_erosion(~boxed)].all()
    # the box's top corners land where this file's projection puts them
    corners = np.array([[lo[0], lo[1], h], [hi[0], lo[1], h], [hi[0], hi[1], h], [lo[0], hi[1], h]])
    for u, v in project(T, corners):
        near = mask[max(0, round(v) - 1) : round(v) + 2, max(0, round(u) - 1) : round(u) + 2]
        assert near.any(), (u, v)
    assert rgb[inner & top][:, 1].mean() > rgb[inner & table][:, 1].mean() + 40
