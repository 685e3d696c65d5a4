"""Teleop trajectories: validation, CSV/NPZ import at any rate, resampling to 30 Hz."""

from __future__ import annotations

import os

import numpy as np

from core.data.conventions import FPS
from core.data.errors import NPZ_READ_ERRORS, DemoFormatError

POSE_DIM = 16  # per arm [x, y, z, qx, qy, qz, qw, openness], left then right
QUAT_SLICES = (slice(3, 7), slice(11, 15))


def sign_consistent(quats: np.ndarray) -> np.ndarray:
    """Flip quaternions (T, 4) so consecutive ones have a non-negative dot product."""
    q = np.array(quats, dtype=np.float64, copy=True)
    # q[i] is flipped when an odd number of the steps up to it reverse the hemisphere
    step = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0
    q[1:][np.cumsum(step) % 2 == 1] *= -1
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
        if not np.all(np.isfinite(n)):
            raise DemoFormatError(
                file, f"arm {arm} quaternion too large at rows {_bad_rows(~np.isfinite(n))}"
            )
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


# -- import -------------------------------------------------------------------------------
ARM_PREFIXES = {
    "left": ("left_", "l_", "left.", "left/", "arm0_"),
    "right": ("right_", "r_", "right.", "right/", "arm1_"),
}
FIELD_ALIASES = {
    "x": ("x", "px", "pos_x"),
    "y": ("y", "py", "pos_y"),
    "z": ("z", "pz", "pos_z"),
    "qx": ("qx", "quat_x", "rot_x"),
    "qy": ("qy", "quat_y", "rot_y"),
    "qz": ("qz", "quat_z", "rot_z"),
    "qw": ("qw", "quat_w", "rot_w"),
    "openness": ("openness", "open", "gripper", "grip"),
}
FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw", "openness")
# time column name -> factor to seconds
TIME_COLUMNS = {
    "t": 1.0,
    "time": 1.0,
    "timestamp": 1.0,
    "time_s": 1.0,
    "timestamp_s": 1.0,
    "stamp": 1.0,
    "t_ms": 1e-3,
    "time_ms": 1e-3,
    "timestamp_ms": 1e-3,
    "t_ns": 1e-9,
    "time_ns": 1e-9,
    "timestamp_ns": 1e-9,
}


def _find_time(columns: dict[str, np.ndarray], file: str) -> np.ndarray:
    for name, factor in TIME_COLUMNS.items():
        if name in columns:
            return np.asarray(columns[name], dtype=np.float64) * factor
    raise DemoFormatError(file, f"missing timestamp column (one of {', '.join(TIME_COLUMNS)})")


def _poses_from_columns(columns: dict[str, np.ndarray], file: str) -> np.ndarray:
    n = len(next(iter(columns.values())))
    out = np.empty((n, POSE_DIM), dtype=np.float64)
    missing = []
    for arm_i, arm in enumerate(("left", "right")):
        for f_i, fname in enumerate(FIELDS):
            found = None
            for prefix in ARM_PREFIXES[arm]:
                for alias in FIELD_ALIASES[fname]:
                    if prefix + alias in columns:
                        found = columns[prefix + alias]
                        break
                if found is not None:
                    break
            if found is None:
                missing.append(f"{arm}_{fname}")
            else:
                out[:, arm_i * 8 + f_i] = found
    if missing:
        raise DemoFormatError(file, f"missing columns: {', '.join(missing)}")
    return out


def _parse_float(value: str, file: str, row: int, col: str) -> float:
    value = value.strip()
    if value == "" or value.lower() in ("nan", "na", "null", "none"):
        return float("nan")
    try:
        return float(value)
    except ValueError:
        raise DemoFormatError(file, f"row {row}, column {col!r}: not a number: {value!r}") from None


def _read_csv_rows(fh, file: str) -> tuple[list[list[float]], list[str]]:
    """Header names and float rows of an open teleop CSV (DemoFormatError naming `file`)."""
    import csv

    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
        except StopIteration:
            raise DemoFormatError(file, "empty file") from None
        names = [h.strip().lower() for h in header]
        rows = []
        for i, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(names):
                raise DemoFormatError(
                    file, f"row {i} has {len(row)} fields, header has {len(names)}"
                )
            rows.append([_parse_float(v, file, i, names[j]) for j, v in enumerate(row)])
    return rows, names


def read_teleop_csv(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Read a teleop CSV with a header row; returns raw (t seconds, poses (T,16))."""
    file = str(path)
    try:
        fh = open(path, newline="", encoding="utf-8-sig")  # tolerate a BOM (spreadsheet exports)
    except FileNotFoundError:
        raise DemoFormatError(file, "missing file") from None
    try:
        rows, names = _read_csv_rows(fh, file)
    except UnicodeDecodeError as exc:
        raise DemoFormatError(file, f"not UTF-8 text: {exc}") from None
    if not rows:
        raise DemoFormatError(file, "no data rows")
    data = np.asarray(rows, dtype=np.float64)
    columns = {name: data[:, j] for j, name in enumerate(names)}
    return _find_time(columns, file), _poses_from_columns(columns, file)


def read_teleop_npz(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Read a teleop NPZ: a time array plus `poses` (T,16), or `left`/`right` (T,8),
    or one array per column named as in the CSV format."""
    file = str(path)
    try:
        z = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise DemoFormatError(file, "missing file") from None
    except NPZ_READ_ERRORS as exc:
        raise DemoFormatError(file, f"not a readable NPZ file: {exc}") from None
    try:
        with z:
            columns = {k.lower(): np.asarray(z[k]) for k in z.files}
    except NPZ_READ_ERRORS as exc:
        raise DemoFormatError(file, f"not a readable NPZ file: {exc}") from None
    t = _find_time(columns, file)
    if "poses" in columns:
        poses = np.asarray(columns["poses"], dtype=np.float64)
    elif "left" in columns and "right" in columns:
        left, right = (np.asarray(columns[k], dtype=np.float64) for k in ("left", "right"))
        if left.shape[1:] != (8,) or right.shape[1:] != (8,) or len(left) != len(right):
            raise DemoFormatError(
                file, f"left/right must be (T, 8), got {left.shape}, {right.shape}"
            )
        poses = np.concatenate([left, right], axis=1)
    else:
        flat = {k: v for k, v in columns.items() if v.ndim == 1}
        poses = _poses_from_columns(flat, file)
    if poses.ndim != 2 or poses.shape[1] != POSE_DIM:
        raise DemoFormatError(file, f"poses must be (T, {POSE_DIM}), got {poses.shape}")
    if t.ndim != 1 or len(t) != len(poses):
        raise DemoFormatError(file, f"{t.shape} timestamps but {len(poses)} poses")
    return t, poses


def read_teleop(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Read and validate a raw teleop file (.csv or .npz) at its recorded rate."""
    suffix = os.path.splitext(str(path))[1].lower()
    if suffix == ".csv":
        t, poses = read_teleop_csv(path)
    elif suffix == ".npz":
        t, poses = read_teleop_npz(path)
    else:
        raise DemoFormatError(path, f"unsupported teleop format {suffix!r} (use .csv or .npz)")
    return check_trajectory(t, poses, path)


def resample(t: np.ndarray, poses: np.ndarray, fps: float = FPS) -> tuple[np.ndarray, np.ndarray]:
    """Resample a validated trajectory onto a uniform `fps` grid starting at t[0].

    Positions and openness are interpolated linearly, rotations by slerp (per arm); the
    output quaternions are unit and sign-consistent. Returns (t - t[0] on the grid, poses).
    """
    from scipy.spatial.transform import Rotation, Slerp

    t = np.asarray(t, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    if len(t) < 2:
        return np.zeros(len(t)), poses.copy()
    duration = t[-1] - t[0]
    n = int(np.floor(duration * fps + 1e-9)) + 1
    grid = t[0] + np.arange(n) / fps
    grid = np.minimum(grid, t[-1])
    out = np.empty((n, POSE_DIM), dtype=np.float64)
    for arm, sl in enumerate(QUAT_SLICES):
        base = arm * 8
        for j in (0, 1, 2, 7):
            out[:, base + j] = np.interp(grid, t, poses[:, base + j])
        rots = Rotation.from_quat(poses[:, sl])  # scalar-last (xyzw), as in our files
        q = Slerp(t, rots)(grid).as_quat()
        if np.dot(q[0], poses[0, sl]) < 0:
            q[0] = -q[0]
        out[:, sl] = sign_consistent(q)
    return grid - t[0], out


def import_teleop(path: str | os.PathLike[str], fps: float = FPS) -> tuple[np.ndarray, np.ndarray]:
    """Read a CSV/NPZ teleop recording at any rate and resample it to `fps`."""
    t, poses = read_teleop(path)
    if len(t) < 2:
        raise DemoFormatError(path, "need at least 2 samples to resample")
    return resample(t, poses, fps)
