"""Later snapshots: optional multi-view RGB-D snapshots taken during a demo, snapshots/<frame>/.

Each is a snapshot folder in exactly the format of snapshot/ (cameras.json + <cam>/rgb.png,
depth.png, optional mask.png), taken at demo frame `frame` (e.g. after a release, when the
grippers have let go). The folder name is the frame number in decimal, without leading zeros.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path
from typing import Any

from core.data.atomic import make_temp_dir, replace_dir
from core.data.errors import DemoFormatError
from core.data.locking import file_lock
from core.data.snapshot import Snapshot, read_snapshot

SNAPSHOTS_DIR = "snapshots"
_FRAME = re.compile(r"^(0|[1-9][0-9]{0,8})$")


def later_snapshot_frames(demo_path: str | os.PathLike[str]) -> list[int]:
    """Frames that have a later snapshot, ascending (folders that are not frame numbers are
    skipped, as are hidden temp folders)."""
    root = Path(demo_path) / SNAPSHOTS_DIR
    if not root.is_dir():
        return []
    return sorted(int(e.name) for e in os.scandir(root) if e.is_dir() and _FRAME.match(e.name))


def later_snapshot_dir(demo_path: str | os.PathLike[str], frame: int) -> Path:
    """Where the later snapshot of `frame` lives (whether or not it exists)."""
    return Path(demo_path) / SNAPSHOTS_DIR / str(int(frame))


def read_later_snapshot(demo_path: str | os.PathLike[str], frame: int) -> Snapshot:
    """The validated later snapshot at `frame` (SnapshotError when missing or malformed)."""
    return read_snapshot(later_snapshot_dir(demo_path, frame))


def check_frame(frame: Any, n_frames: int, file: str | os.PathLike[str]) -> int:
    """`frame` as an int in [0, n_frames) (n_frames 0: no trajectory yet, any frame >= 0)."""
    if isinstance(frame, bool) or not isinstance(frame, int):
        raise DemoFormatError(file, f"frame must be an integer, got {frame!r}")
    if frame < 0 or (n_frames > 0 and frame >= n_frames):
        raise DemoFormatError(
            file, f"frame {frame} is outside the demo's trajectory (0..{n_frames - 1})"
        )
    return frame


def add_later_snapshot(
    demo: Any, source: str | os.PathLike[str] | Snapshot, frame: int, replace: bool = False
) -> Path:
    """Validate a snapshot folder (decoding every image once) and copy it in at `frame`.

    All-or-nothing: the copy is built in a hidden folder, validated again and renamed into
    place; on any error the demo is unchanged.
    """
    from core.data.snapshot import copy_snapshot

    snap = source if isinstance(source, Snapshot) else read_snapshot(source)
    for cam in snap.cameras:  # headers can lie about the pixels
        snap.rgb(cam.name), snap.depth(cam.name), snap.mask(cam.name)
    dest = later_snapshot_dir(demo.path, check_frame(frame, demo.meta.n_frames, snap.path))
    if dest.exists() and not replace:
        raise FileExistsError(f"{dest}: the demo already has a snapshot at frame {frame}")
    dest.parent.mkdir(exist_ok=True)
    tmp = make_temp_dir(dest.parent, prefix=f".tmp-{frame}-")
    try:
        copy_snapshot(snap, tmp)
        read_snapshot(tmp)
        with file_lock(demo.path / ".lock"):
            replace_dir(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dest
