"""Wrist-camera calibration stored with the streams: wrist/cameras.json.

Each wrist camera is fixed to one gripper: OpenCV intrinsics `K` and `T_gripper_cam`, the
camera pose in that gripper's frame (the per-arm pose of the teleop trajectory: TCP origin,
+z approach). Its world pose at frame t is `T_world_gripper(poses[t]) @ T_gripper_cam`.

```json
{"frame": "gripper", "cameras": [{"name": "left", "arm": "left", "width": 224,
  "height": 224, "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "T_gripper_cam": [[...4x4...]]}]}
```
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.data.atomic import atomic_write_json, make_temp_dir, replace_dir
from core.data.errors import DemoFormatError
from core.data.snapshot import CameraInfo, SnapshotError

WRIST_DIR = "wrist"
CAMERAS_FILE = "cameras.json"
ARMS = ("left", "right")


@dataclass(frozen=True)
class WristCamera:
    """One calibrated wrist camera: intrinsics and its pose in its gripper's frame."""

    name: str
    arm: str  # "left" | "right": which gripper (which 8 values of a pose row) carries it
    width: int
    height: int
    K: np.ndarray  # (3, 3)
    T_gripper_cam: np.ndarray  # (4, 4), camera -> gripper (OpenCV camera axes)

    @property
    def arm_index(self) -> int:
        return ARMS.index(self.arm)

    def T_world_cam(self, gripper_pose7: np.ndarray) -> np.ndarray:
        """World pose (4x4) of the camera with its gripper at `[x, y, z, qx, qy, qz, qw]`."""
        from scipy.spatial.transform import Rotation

        g = np.asarray(gripper_pose7, dtype=np.float64)
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(g[3:7]).as_matrix()
        T[:3, 3] = g[:3]
        return T @ self.T_gripper_cam

    def at(self, gripper_pose7: np.ndarray) -> CameraInfo:
        """The camera as a snapshot CameraInfo at one gripper pose."""
        return CameraInfo(
            self.name, self.width, self.height, self.K, self.T_world_cam(gripper_pose7)
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "arm": self.arm,
            "width": int(self.width),
            "height": int(self.height),
            "K": np.asarray(self.K, dtype=float).tolist(),
            "T_gripper_cam": np.asarray(self.T_gripper_cam, dtype=float).tolist(),
        }


def _parse(entry: Any, file: Path, index: int) -> WristCamera:
    where = f"cameras[{index}]"
    if not isinstance(entry, dict):
        raise DemoFormatError(file, f"{where} must be an object")
    for key in ("name", "arm", "width", "height", "K", "T_gripper_cam"):
        if key not in entry:
            raise DemoFormatError(file, f"{where} is missing key {key!r}")
    if entry["arm"] not in ARMS:
        raise DemoFormatError(file, f"{where}: arm must be one of {ARMS}, got {entry['arm']!r}")
    try:  # name, size, K and the rigid pose are checked as the snapshot cameras' (same rules)
        info = CameraInfo.from_dict({**entry, "T_world_cam": entry["T_gripper_cam"]}, file)
    except SnapshotError as exc:
        raise DemoFormatError(file, exc.reason.replace("T_world_cam", "T_gripper_cam")) from None
    return WristCamera(info.name, entry["arm"], info.width, info.height, info.K, info.T_world_cam)


def parse_wrist_cameras(path: str | os.PathLike[str]) -> list[WristCamera]:
    """Validate a wrist cameras.json; errors name the file and the key."""
    file = Path(path)
    try:
        doc = json.loads(file.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DemoFormatError(file, "missing file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DemoFormatError(file, f"invalid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise DemoFormatError(file, "top level must be a JSON object")
    if doc.get("frame", "gripper") != "gripper":
        raise DemoFormatError(file, f"frame must be 'gripper', got {doc.get('frame')!r}")
    cams = doc.get("cameras")
    if not isinstance(cams, list) or not cams:
        raise DemoFormatError(file, "'cameras' must be a non-empty list")
    out = [_parse(c, file, i) for i, c in enumerate(cams)]
    names = [c.name for c in out]
    if len(set(names)) != len(names):
        raise DemoFormatError(file, f"duplicate camera names in {names}")
    return out


def write_wrist_cameras(path: str | os.PathLike[str], cameras: list[WristCamera]) -> None:
    """Write cameras.json atomically (validated by reading it back from a dict first)."""
    doc = {"frame": "gripper", "cameras": [c.to_dict() for c in cameras]}
    for i, entry in enumerate(doc["cameras"]):
        _parse(entry, Path(path), i)
    atomic_write_json(Path(path), doc)


def demo_wrist_cameras(demo_path: str | os.PathLike[str]) -> list[WristCamera] | None:
    """A demo's calibrated wrist cameras (wrist/cameras.json), or None when it has none."""
    file = Path(demo_path) / WRIST_DIR / CAMERAS_FILE
    return parse_wrist_cameras(file) if file.exists() else None


def check_streams(cameras: list[WristCamera], folder: Path, n_frames: int | None) -> None:
    """Every calibrated camera has a readable `<name>.mp4` of its size (and `n_frames` long)."""
    import cv2

    for cam in cameras:
        video = folder / f"{cam.name}.mp4"
        if not video.is_file():
            raise DemoFormatError(video, f"missing stream of calibrated camera {cam.name!r}")
        cap = cv2.VideoCapture(str(video))
        try:
            if not cap.isOpened():
                raise DemoFormatError(video, "cannot be opened as a video")
            size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
            count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        finally:
            cap.release()
        if size != (cam.width, cam.height):
            raise DemoFormatError(
                video,
                f"frames are {size[0]}x{size[1]} but cameras.json says {cam.width}x{cam.height}",
            )
        if n_frames and count != n_frames:
            raise DemoFormatError(video, f"{count} frames but the trajectory has {n_frames}")


def check_depth_streams(cameras: list[WristCamera], folder: Path, n_frames: int | None) -> list:
    """Validate the optional `<name>_depth/` folders (16-bit PNG frames, core.data.wrist_depth)
    of calibrated cameras; returns the names of the cameras that have one."""
    from core.data.wrist_depth import depth_cameras, depth_dir, read_depth_frames

    known = {c.name: c for c in cameras}
    found = depth_cameras(folder)
    for name in found:
        if name not in known:
            raise DemoFormatError(
                depth_dir(folder, name), f"depth of a camera not in {CAMERAS_FILE}: {name!r}"
            )
        cam = known[name]
        read_depth_frames(depth_dir(folder, name), n_frames, (cam.width, cam.height))
    return found


def import_wrist(demo: Any, folder: str | os.PathLike[str], replace: bool = False) -> Path:
    """Copy a wrist folder (cameras.json + one `<name>.mp4` per camera, optionally a
    `<name>_depth/` folder of 16-bit PNG depth frames each) into a demo.

    Everything is validated first; the demo's wrist/ is swapped in whole, so a bad input
    leaves the demo as it was.
    """
    from core.data.wrist_depth import depth_dir

    src = Path(folder)
    cameras = parse_wrist_cameras(src / CAMERAS_FILE)
    check_streams(cameras, src, demo.meta.n_frames or None)
    with_depth = check_depth_streams(cameras, src, demo.meta.n_frames or None)
    dest = demo.path / WRIST_DIR
    if dest.exists() and not replace:
        raise FileExistsError(f"{dest}: demo already has wrist streams (use --replace)")
    tmp = make_temp_dir(demo.path, prefix=".tmp-wrist-")
    try:
        for cam in cameras:
            shutil.copyfile(src / f"{cam.name}.mp4", tmp / f"{cam.name}.mp4")
        for name in with_depth:
            shutil.copytree(depth_dir(src, name), depth_dir(tmp, name))
        write_wrist_cameras(tmp / CAMERAS_FILE, cameras)
        replace_dir(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dest
