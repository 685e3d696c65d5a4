"""Input checks of the rope twin: particle arrays and 16-value gripper poses."""

from __future__ import annotations

import warnings

import numpy as np


def validate_particles(particles: np.ndarray, what: str = "particles") -> np.ndarray:
    """(N, 3) finite float64 array with N >= 3, else a ValueError that says what is wrong."""
    arr = np.asarray(particles, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{what} must have shape (N, 3), got {arr.shape}")
    if arr.shape[0] < 3:
        raise ValueError(f"{what} needs at least 3 particles, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr).all(axis=1))[0, 0])
        raise ValueError(f"{what} contains non-finite values (first at particle {bad})")
    return arr


def validate_poses(poses: np.ndarray, what: str = "poses") -> np.ndarray:
    """(..., 16) finite array; quaternions normalised (with a warning when they were not).

    Called once per simulated frame, so it makes few numpy calls (all arms at once)."""
    arr = np.array(poses, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 16:
        raise ValueError(
            f"{what} must be 16 values per frame ([x,y,z,qx,qy,qz,qw,open] x 2 arms), "
            f"got shape {arr.shape}"
        )
    if not np.isfinite(arr).all():
        raise ValueError(f"{what} contains non-finite values")
    arms = arr.reshape(*arr.shape[:-1], 2, 8)  # a view: edits land in arr
    q = arms[..., 3:7]
    norm = np.sqrt(np.einsum("...i,...i->...", q, q))  # (..., 2)
    off = np.abs(norm - 1.0) > 1e-3
    if off.any():
        per_arm = norm.reshape(-1, 2)
        for arm in range(2):
            n = per_arm[:, arm]
            if np.any(n < 1e-9):
                raise ValueError(f"{what}: arm {arm} has a zero quaternion")
            if np.any(np.abs(n - 1.0) > 1e-3):
                warnings.warn(
                    f"{what}: arm {arm} quaternions are not unit length "
                    f"(norm {n.min():.4f}..{n.max():.4f}); normalising",
                    stacklevel=3,
                )
    q /= norm[..., None]
    np.clip(arms[..., 7], 0.0, 1.0, out=arms[..., 7])
    return arr
