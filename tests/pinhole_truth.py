"""A camera and a scene whose images are computed here by the pinhole formula, independently
of core.synth's renderer and core.perception's fusion, so each can be checked against it.

OpenCV convention (DESIGN.md): x right, y down, z forward; pixel (row i, column j) has its
centre at image coordinates (u, v) = (j, i); u = fx * x / z + cx, v = fy * y / z + cy.
"""

from __future__ import annotations

import numpy as np

W, H = 64, 48
# non-square pixels and an off-centre principal point: a swapped fx/fy or a centred cx shows
K = np.array([[71.0, 0.0, 29.3], [0.0, 63.0, 25.6], [0.0, 0.0, 1.0]])
BOX = (np.array([-0.06, -0.04]), np.array([0.05, 0.07]), 0.08)  # xy min, xy max, top height


def camera_pose() -> np.ndarray:
    """T_world_cam of a camera 0.5 m from the table's origin, its optical axis tilted 35 deg
    from straight down and turned 20 deg about the vertical (depth changes across the image)."""

    def rot(axis: str, deg: float) -> np.ndarray:
        c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
        if axis == "x":
            return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])

    down = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # camera z along world -z
    T = np.eye(4)
    T[:3, :3] = rot("z", 20.0) @ rot("x", 35.0) @ down
    T[:3, 3] = -0.5 * T[:3, 2]  # the optical axis passes through the world origin
    return T


def pixel_rays(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin (3,) and world directions (H, W, 3) whose camera z component is 1."""
    j, i = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    d_cam = np.stack([(j - K[0, 2]) / K[0, 0], (i - K[1, 2]) / K[1, 1], np.ones_like(j)], -1)
    return T[:3, 3], d_cam @ T[:3, :3].T


def truth_images(T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What the camera sees of the table plane z = 0 with the BOX standing on it: depth (H, W)
    along the optical axis, and masks of the pixels seeing the box top, a box side, the table."""
    origin, d = pixel_rays(T)
    lo, hi, top = BOX
    box_lo, box_hi = np.array([lo[0], lo[1], 0.0]), np.array([hi[0], hi[1], top])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (box_lo - origin) / d, (box_hi - origin) / d
    enter = np.minimum(t1, t2)
    t_in, axis = enter.max(axis=-1), enter.argmax(axis=-1)
    t_out = np.maximum(t1, t2).min(axis=-1)
    hit = (t_in < t_out) & (t_out > 0)
    t_table = -origin[2] / d[..., 2]
    depth = np.where(hit, t_in, t_table)  # the direction's camera z is 1: t is the depth
    top_px = hit & (axis == 2)
    side_px = hit & (axis != 2)
    return depth, top_px, side_px, ~hit


def project(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """World points (P, 3) -> image coordinates (P, 2)."""
    p = (np.asarray(points, float) - T[:3, 3]) @ T[:3, :3]  # R^T (X - t)
    u = K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2]
    v = K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]
    return np.stack([u, v], 1)
