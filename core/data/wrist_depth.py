"""Wrist depth streams: one 16-bit PNG per frame, lossless, beside each camera's RGB MP4.

`wrist/<cam>_depth/000000.png ...`: depth along the optical axis in millimetres (uint16), 0 =
no measurement, one file per frame of the demo (30 Hz, the teleop's frame count), the size of
the camera's RGB stream. Same cameras and calibration as `wrist/<cam>.mp4`
(core.data.wrist_cameras). Frames are written and read with OpenCV (PNG keeps 16 bits).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from core.data.errors import DemoFormatError

DEPTH_SUFFIX = "_depth"
DEPTH_UNITS_PER_M = 1000.0  # stored values are millimetres
_FRAME = re.compile(r"^(\d{6})\.png$")


def depth_dir(wrist_dir: str | os.PathLike[str], cam: str) -> Path:
    """The folder of camera `cam`'s depth frames inside a wrist/ folder."""
    return Path(wrist_dir) / f"{cam}{DEPTH_SUFFIX}"


def depth_cameras(wrist_dir: str | os.PathLike[str]) -> list[str]:
    """Cameras with a depth folder in `wrist_dir`, sorted."""
    d = Path(wrist_dir)
    if not d.is_dir():
        return []
    return sorted(
        p.name[: -len(DEPTH_SUFFIX)]
        for p in d.iterdir()
        if p.is_dir() and p.name.endswith(DEPTH_SUFFIX) and not p.name.startswith(".")
    )


def metres_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """(…) depth in metres -> uint16 millimetres (rounded; invalid, negative or > 65.535 m -> 0)."""
    d = np.asarray(depth_m, dtype=np.float64)
    mm = np.round(np.nan_to_num(d, nan=0.0, posinf=0.0, neginf=0.0) * DEPTH_UNITS_PER_M)
    mm[(mm < 0) | (mm > np.iinfo(np.uint16).max)] = 0
    return mm.astype(np.uint16)


def write_depth_frames(folder: str | os.PathLike[str], depth_mm: np.ndarray) -> None:
    """Write (T, H, W) uint16 millimetres as folder/000000.png ... (folder made here)."""
    import cv2

    arr = np.asarray(depth_mm)
    if arr.ndim != 3 or arr.dtype != np.uint16:
        raise ValueError(f"depth frames must be (T, H, W) uint16 mm, got {arr.shape} {arr.dtype}")
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    for t, frame in enumerate(arr):
        if not cv2.imwrite(str(out / f"{t:06d}.png"), frame):
            raise OSError(f"{out / f'{t:06d}.png'}: could not be written")


def _frame_files(folder: Path) -> list[Path]:
    names = sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))
    bad = [n for n in names if not _FRAME.match(n)]
    if bad:
        raise DemoFormatError(folder / bad[0], "not a depth frame (expected NNNNNN.png)")
    for i, name in enumerate(names):
        if int(_FRAME.match(name).group(1)) != i:
            raise DemoFormatError(folder / f"{i:06d}.png", "missing frame (numbers must be 0..T-1)")
    return [folder / n for n in names]


def read_depth_frames(
    folder: str | os.PathLike[str],
    n_frames: int | None = None,
    size: tuple[int, int] | None = None,
) -> np.ndarray:
    """(T, H, W) uint16 mm from a depth folder, validated: every frame a single-channel 16-bit
    PNG of one size (`size` = (width, height) when given), `n_frames` of them when given.
    A bad file is a DemoFormatError naming it."""
    import cv2

    d = Path(folder)
    if not d.is_dir():
        raise DemoFormatError(d, "missing depth folder")
    files = _frame_files(d)
    if not files:
        raise DemoFormatError(d, "no depth frames")
    if n_frames is not None and len(files) != n_frames:
        raise DemoFormatError(d, f"{len(files)} depth frames but the trajectory has {n_frames}")
    frames = []
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise DemoFormatError(f, "cannot be read as a PNG image")
        if img.ndim != 2 or img.dtype != np.uint16:
            chans = 1 if img.ndim == 2 else img.shape[2]
            raise DemoFormatError(
                f, f"depth must be a 16-bit single-channel PNG, got {chans} channel(s) {img.dtype}"
            )
        wh = (img.shape[1], img.shape[0])
        if size is None and frames:
            size = (frames[0].shape[1], frames[0].shape[0])
        if size is not None and wh != tuple(size):
            raise DemoFormatError(f, f"frame is {wh[0]}x{wh[1]}, expected {size[0]}x{size[1]}")
        frames.append(img)
    return np.stack(frames)
