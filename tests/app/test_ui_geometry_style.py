"""app/ui's drawing helpers: the rope tube mesh, quaternion order for viser, layer colours."""

from __future__ import annotations

import numpy as np
import pytest

from app.ui import geometry, style


def test_xyzw_to_wxyz_agrees_with_viser() -> None:
    from scipy.spatial.transform import Rotation
    from viser import transforms as tf

    r = Rotation.random(20, random_state=4)
    wxyz = geometry.xyzw_to_wxyz(r.as_quat())
    for q, m in zip(wxyz, r.as_matrix(), strict=True):
        np.testing.assert_allclose(tf.SO3(q).as_matrix(), m, atol=1e-9)


def test_tube_is_a_closed_outward_mesh_of_the_right_size() -> None:
    import trimesh

    r, sides, length = 0.01, 8, 0.3
    pts = np.stack([np.linspace(0, length, 16), np.zeros(16), np.zeros(16)], 1)
    v, f = geometry.tube_vertices(pts, r, sides), geometry.tube_faces(len(pts), sides)
    assert v.shape == (16 * sides + 2, 3) and f.max() == len(v) - 1
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    # a prism of the regular polygon plus two cone caps reaching r/2 past the ends
    polygon = 0.5 * sides * r * r * np.sin(2 * np.pi / sides)
    assert mesh.volume == pytest.approx(polygon * (length + r / 3), rel=1e-4)  # > 0: outward
    ring = v[: 16 * sides]
    np.testing.assert_allclose(np.linalg.norm(ring[:, 1:], axis=1), r, rtol=1e-6)
    bent = np.stack([np.cos(np.linspace(0, 3, 30)), np.sin(np.linspace(0, 3, 30)), np.zeros(30)])
    vb = geometry.tube_vertices(bent.T, r, sides)[: 30 * sides].reshape(30, sides, 3)
    np.testing.assert_allclose(np.linalg.norm(vb - bent.T[:, None], axis=2), r, rtol=1e-5)


def test_sphere_and_segments() -> None:
    v, f = geometry.sphere(1)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, rtol=1e-6)
    assert f.dtype == np.uint32 and f.max() == len(v) - 1
    pts = np.arange(12, dtype=float).reshape(4, 3)
    seg = geometry.polyline_segments(pts)
    assert seg.shape == (3, 2, 3)
    np.testing.assert_array_equal(seg[:, 0], pts[:-1])
    np.testing.assert_array_equal(seg[:, 1], pts[1:])


def test_colours() -> None:
    from core.data.rope_params import ROPE_PRESETS

    assert style.hex_colour((255, 0, 16)) == "#ff0010"
    assert style.confidence_colour(0.0) == (230, 60, 40)  # doubtful: red
    assert style.confidence_colour(1.0) == (40, 220, 60)  # sure: green
    assert style.confidence_colour(-3) == style.confidence_colour(0.0)
    assert style.confidence_colour(7) == style.confidence_colour(1.0)
    ramp = np.array([style.confidence_colour(c) for c in np.linspace(0, 1, 21)])
    assert np.all(np.diff(ramp[:, 0]) <= 0) and np.all(np.diff(ramp[:, 1]) >= 0)
    assert np.all((ramp >= 0) & (ramp <= 255))
    layer = {
        style.HUMAN,
        style.PARTICLE_POLICY,
        style.VISION_POLICY,
        style.RGBD_POLICY,
        style.GHOST,
    }
    assert len(layer) == 5
    ropes = {tuple(int(round(255 * c)) for c in p.colour) for p in ROPE_PRESETS.values()}
    assert not layer & ropes  # no layer reuses a rope's colour
    assert style.CHUNK_COLOURS == {
        "human": style.HUMAN,
        "particles": style.PARTICLE_POLICY,
        "vision": style.VISION_POLICY,
        "rgbd": style.RGBD_POLICY,
    }
    legend = style.legend_markdown()
    for rgb in (*layer, style.SELECTED, style.PENDING, style.GRIPPER_LEFT):
        assert style.hex_colour(rgb) in legend
