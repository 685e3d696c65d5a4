"""core.sim.quat (scipy's Rotation, xyzw) and what the twin builds with it: the convention,
products, inverses, shortest arcs, and twist-free capsule frames along a curved rope."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from core.sim import quat as Q
from core.sim.geometry import segment_frames


def test_xyzw_convention_top_down_grasp() -> None:
    # (1, 0, 0, 0) xyzw is 180 degrees about x: the gripper's +z points down at the table
    np.testing.assert_allclose(Q.rotate([1.0, 0, 0, 0], Q.Z_AXIS), [0, 0, -1], atol=1e-15)
    quarter_z = [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    np.testing.assert_allclose(Q.rotate(quarter_z, [1.0, 0, 0]), [0, 1, 0], atol=1e-15)


def test_product_inverse_and_batches() -> None:
    rng = np.random.default_rng(1)
    a, b = Rotation.random(50, random_state=2).as_quat(), Rotation.random(50, random_state=3)
    b = b.as_quat()
    v = rng.normal(size=(50, 3))
    # a * b applies b first, then a
    np.testing.assert_allclose(Q.rotate(Q.multiply(a, b), v), Q.rotate(a, Q.rotate(b, v)))
    ident = Q.multiply(a, Q.conjugate(a))
    np.testing.assert_allclose(np.abs(ident[:, 3]), 1.0, atol=1e-12)
    np.testing.assert_allclose(Q.rotate(Q.conjugate(a), Q.rotate(a, v)), v, atol=1e-12)
    # one quaternion, many vectors (the capsule axes of a rope)
    assert Q.rotate(a[0], v).shape == (50, 3)


@pytest.mark.parametrize("b", [[0.3, -0.2, 0.9], [0, 0, -1.0], [1e-9, 0, -1.0], [0, 0, 1.0]])
def test_shortest_arc(b) -> None:
    a = np.array([0.0, 0.0, 1.0])
    b = np.asarray(b) / np.linalg.norm(b)
    q = Q.from_two_vectors(a, b)
    np.testing.assert_allclose(Q.rotate(q, a), b, atol=1e-9)
    angle = Rotation.from_quat(q).magnitude()
    assert angle == pytest.approx(np.arccos(np.clip(a @ b, -1, 1)), abs=1e-6)


def test_capsule_frames_follow_the_rope_without_twist() -> None:
    s = np.linspace(0, 2 * np.pi, 60)
    pts = np.stack([0.3 * np.cos(s), 0.3 * np.sin(s), 0.05 * s], axis=1)  # a helix
    centres, quats = segment_frames(pts)
    d = np.diff(pts, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    np.testing.assert_allclose(centres, 0.5 * (pts[1:] + pts[:-1]))
    np.testing.assert_allclose(Q.rotate(quats, Q.Z_AXIS), d, atol=1e-12)
    # parallel transport: each step turns about the axis perpendicular to both segments only
    step = Rotation.from_quat(quats[1:]) * Rotation.from_quat(quats[:-1]).inv()
    rotvec = step.as_rotvec()
    np.testing.assert_allclose(np.sum(rotvec * d[1:], axis=1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(rotvec * d[:-1], axis=1), 0.0, atol=1e-12)


def test_single_rotation_fast_path_equals_scipy() -> None:
    """rotate() of one quaternion and one vector (closed form) equals scipy's apply."""
    rng = np.random.default_rng(4)
    for q in Rotation.random(20, random_state=5).as_quat():
        v = rng.normal(size=3)
        np.testing.assert_allclose(Q.rotate(q, v), Rotation.from_quat(q).apply(v), atol=1e-12)
        np.testing.assert_allclose(Q.rotate(3.0 * q, v), Rotation.from_quat(q).apply(v), atol=1e-12)
        np.testing.assert_allclose(Q.conjugate(2.0 * q), Rotation.from_quat(q).inv().as_quat())
