"""Wrist-camera streams stored as MP4 (OpenCV/FFmpeg), read back as (T, H, W, 3) uint8 RGB."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from core.data.conventions import FPS
from core.data.errors import DemoFormatError

FOURCC = "mp4v"  # MPEG-4 Part 2: what opencv-python's bundled FFmpeg can encode everywhere


def write_mp4(path: str | os.PathLike[str], frames: np.ndarray, fps: float = FPS) -> Path:
    """Encode RGB frames (T, H, W, 3) uint8 to `path` atomically (temp file + rename)."""
    import cv2

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[3] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise DemoFormatError(path, f"frames must be (T,H,W,3) uint8 with T>0, got {frames.shape}")
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1:3]
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".mp4", dir=target.parent)
    os.close(fd)
    try:
        writer = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*FOURCC), float(fps), (w, h))
        if not writer.isOpened():
            raise DemoFormatError(target, f"OpenCV cannot open an {FOURCC} video writer")
        try:
            for frame in frames:
                writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        finally:
            writer.release()
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return target


def video_info(path: str | os.PathLike[str]) -> tuple[int, int, int, float]:
    """(n_frames, height, width, fps) from the container header, without decoding."""
    import cv2

    if not Path(path).exists():
        raise DemoFormatError(path, "missing file")
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise DemoFormatError(path, "cannot be opened as a video")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
    finally:
        cap.release()
    return n, h, w, fps


def read_mp4(path: str | os.PathLike[str]) -> np.ndarray:
    """Decode every frame of an MP4 into (T, H, W, 3) uint8 RGB."""
    import cv2

    if not Path(path).exists():
        raise DemoFormatError(path, "missing file")
    cap = cv2.VideoCapture(str(path))
    frames = []
    try:
        if not cap.isOpened():
            raise DemoFormatError(path, "cannot be opened as a video")
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    finally:
        cap.release()
    if not frames:
        raise DemoFormatError(path, "video has no decodable frames")
    return np.stack(frames)
