"""core.sim.quat against scipy's Rotation (xyzw, scalar last, like ropetwin's files)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from core.sim import quat as Q


def _same_rotation(a: np.ndarray, b: np.ndarray) -> None:
    """Equal as rotations: q and -q are the same one."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    np.testing.assert_allclose(np.abs(np.sum(a * b, axis=-1)), 1.0, atol=1e-9)


@pytest.fixture
def rots() -> tuple[Rotation, Rotation]:
    return Rotation.random(50, random_state=1), Rotation.random(50, random_state=2)


def test_multiply_conjugate_normalize(rots) -> None:
    a, b = rots
    _same_rotation(Q.multiply(a.as_quat(), b.as_quat()), (a * b).as_quat())
    _same_rotation(Q.conjugate(a.as_quat()), a.inv().as_quat())
    ident = Q.multiply(a.as_quat(), Q.conjugate(a.as_quat()))
    np.testing.assert_allclose(ident, np.tile([0, 0, 0, 1.0], (50, 1)), atol=1e-12)
    scaled = a.as_quat() * np.linspace(0.1, 7, 50)[:, None]
    np.testing.assert_allclose(Q.normalize(scaled), a.as_quat(), atol=1e-12)


def test_matrix_and_rotate(rots) -> None:
    a, _ = rots
    np.testing.assert_allclose(Q.to_matrix(a.as_quat()), a.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(Q.to_matrix(3.0 * a.as_quat()), a.as_matrix(), atol=1e-12)
    v = np.random.default_rng(0).normal(size=(50, 3))
    np.testing.assert_allclose(Q.rotate(a.as_quat(), v), a.apply(v), atol=1e-12)
    # a top-down grasp (1, 0, 0, 0) turns the gripper's +z approach to point down
    np.testing.assert_allclose(Q.rotate(np.array([1.0, 0, 0, 0]), [0, 0, 1.0]), [0, 0, -1.0])


def test_from_two_vectors_is_the_shortest_arc() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(40, 3))
    b = rng.normal(size=(40, 3))
    q = Q.from_two_vectors(a, b)
    an = a / np.linalg.norm(a, axis=1, keepdims=True)
    bn = b / np.linalg.norm(b, axis=1, keepdims=True)
    np.testing.assert_allclose(Rotation.from_quat(q).apply(an), bn, atol=1e-9)
    angle = Rotation.from_quat(q).magnitude()
    np.testing.assert_allclose(angle, np.arccos(np.clip(np.sum(an * bn, 1), -1, 1)), atol=1e-7)
    for v in ([0, 0, 1.0], [1.0, 0, 0], [0.3, -0.2, 0.9]):  # antiparallel: a half turn
        v = np.asarray(v) / np.linalg.norm(v)
        r = Rotation.from_quat(Q.from_two_vectors(v, -v))
        np.testing.assert_allclose(r.apply(v), -v, atol=1e-9)
        assert r.magnitude() == pytest.approx(np.pi)


def test_slerp_matches_scipy_and_takes_the_short_way(rots) -> None:
    a, b = rots
    for t in (0.0, 0.25, 0.5, 0.9, 1.0):
        got = Q.slerp(a.as_quat(), b.as_quat(), t)
        want = np.stack(
            [Slerp([0, 1], Rotation.concatenate([a[i], b[i]]))(t).as_quat() for i in range(50)]
        )
        _same_rotation(got, want)
    qa, qb = a.as_quat()[0], b.as_quat()[0]
    _same_rotation(Q.slerp(qa, -qb, 0.5), Q.slerp(qa, qb, 0.5))  # -q is the same rotation
    ts = np.linspace(0, 1, 7)
    _same_rotation(Q.slerp(qa, qb, ts), Slerp([0, 1], Rotation.from_quat([qa, qb]))(ts).as_quat())
    np.testing.assert_allclose(Q.slerp(qa, qa * (1 + 1e-12), 0.3), qa, atol=1e-9)  # near-equal
