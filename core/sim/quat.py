"""Quaternion maths of the twin, all through scipy's `Rotation` (xyzw, scalar last, as every
ropetwin file stores them): the one place core.sim turns, composes and aligns rotations."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

Z_AXIS = np.array([0.0, 0.0, 1.0])


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b (xyzw; apply b, then a), unit length."""
    return (Rotation.from_quat(a) * Rotation.from_quat(b)).as_quat()


def conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse of unit quaternion(s) (normalised, as `Rotation.inv` gives it)."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([-1.0, -1.0, -1.0, 1.0]) / np.linalg.norm(q, axis=-1, keepdims=True)


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vector(s) v rotated by quaternion(s) q (broadcast as `Rotation.apply`).

    One unit quaternion and one vector (the grip-slip check, every frame) take the closed form
    v + 2 w (u x v) + 2 u x (u x v): building a `Rotation` costs ~30x more than the sum."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    if q.shape == (4,) and v.shape == (3,):
        x, y, z, w = (q / np.sqrt(q @ q)).tolist()
        a, b, c = v.tolist()
        tx, ty, tz = 2.0 * (y * c - z * b), 2.0 * (z * a - x * c), 2.0 * (x * b - y * a)
        return np.array(
            [
                a + w * tx + (y * tz - z * ty),
                b + w * ty + (z * tx - x * tz),
                c + w * tz + (x * ty - y * tx),
            ]
        )
    return Rotation.from_quat(q).apply(v)


def from_two_vectors(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The shortest-arc quaternion turning direction a onto direction b (180 degrees about an
    axis perpendicular to a when they are opposite)."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    if np.dot(a, b) < -1.0 + 1e-12:
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return Rotation.from_rotvec(np.pi * perp / np.linalg.norm(perp)).as_quat()
    rot, _ = Rotation.align_vectors(b[None], a[None])
    return rot.as_quat()
