"""Teleop trajectories: validation, CSV/NPZ import at any rate, resampling to 30 Hz."""

from __future__ import annotations

import os

import numpy as np

from core.data.errors import DemoFormatError

POSE_DIM = 16  # per arm [x, y, z, qx, qy, qz, qw, openness], left then right
QUAT_SLICES = (slice(3, 7), slice(11, 15))


def sign_consistent(quats: np.ndarray) -> np.ndarray:
    """Flip quaternions (T, 4) so consecutive ones have a non-negative dot product."""
    q = np.array(quats, dtype=np.float64, copy=True)
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def check_trajectory(
    t: np.ndarray, poses: np.ndarray, file: str | os.PathLike[str]
) -> tuple[np.ndarray, np.ndarray]:
    """Validate a (T,) time vector and (T,16) poses; returns float64 copies with unit,
    sign-consistent quaternions. Raises DemoFormatError naming `file`."""
    t = np.asarray(t, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != POSE_DIM:
        raise DemoFormatError(file, f"poses must be (T, {POSE_DIM}), got shape {poses.shape}")
    if len(poses) < 1:
        raise DemoFormatError(file, "trajectory is empty")
    if t.shape != (len(poses),):
        raise DemoFormatError(file, f"t must be ({len(poses)},), got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise DemoFormatError(
            file, f"timestamps contain NaN/inf at rows {_bad_rows(~np.isfinite(t))}"
        )
    bad = ~np.isfinite(poses).all(axis=1)
    if bad.any():
        raise DemoFormatError(file, f"poses contain NaN/inf at rows {_bad_rows(bad)}")
    dt = np.diff(t)
    if np.any(dt < 0):
        raise DemoFormatError(file, f"timestamps go backwards at rows {_bad_rows(dt < 0, 1)}")
    if np.any(dt == 0):
        raise DemoFormatError(file, f"duplicated timestamps at rows {_bad_rows(dt == 0, 1)}")
    out = poses.copy()
    for arm, sl in enumerate(QUAT_SLICES):
        q = out[:, sl]
        n = np.linalg.norm(q, axis=1)
        if np.any(n < 1e-6):
            raise DemoFormatError(
                file, f"arm {arm} quaternion has zero norm at rows {_bad_rows(n < 1e-6)}"
            )
        out[:, sl] = sign_consistent(q / n[:, None])
    opn = out[:, [7, 15]]
    if np.any(opn < -1e-6) or np.any(opn > 1 + 1e-6):
        raise DemoFormatError(file, "gripper openness must lie in [0, 1]")
    out[:, [7, 15]] = np.clip(opn, 0.0, 1.0)
    return t, out


def _bad_rows(mask: np.ndarray, offset: int = 0, limit: int = 5) -> str:
    rows = (np.flatnonzero(mask) + offset).tolist()
    more = f" (+{len(rows) - limit} more)" if len(rows) > limit else ""
    return ", ".join(map(str, rows[:limit])) + more
