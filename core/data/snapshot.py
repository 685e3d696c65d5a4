"""Snapshot folder reader/writer: multi-view RGB-D captures in the format of DESIGN.md.

`read_snapshot` validates `cameras.json` and every image header (size, bit depth, colour type)
without decoding pixels; pixels are decoded lazily by `Snapshot.rgb/depth/mask`.
"""

from __future__ import annotations

import functools
import json
import os
import re
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationInfo,
    WithJsonSchema,
    model_validator,
)

from core.data.atomic import atomic_write_bytes, atomic_write_json
from core.data.errors import DemoFormatError
from core.data.validation import integral, validate_doc

CAMERAS_FILE = "cameras.json"
MAX_CAMERAS = 8
_CAM_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}$")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# PNG colour types: 0 grey, 2 RGB, 3 palette, 4 grey+alpha, 6 RGBA
_COLOUR_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


class SnapshotError(DemoFormatError):
    """A snapshot folder is malformed; `file` names the file, `reason` the key or problem."""


@dataclass(frozen=True)
class CameraInfo:
    """One calibrated RGB-D camera: OpenCV intrinsics and the camera-to-world pose."""

    name: str
    width: int
    height: int
    K: np.ndarray  # (3, 3) float64
    T_world_cam: np.ndarray  # (4, 4) float64, camera -> world (OpenCV camera axes)
    depth_scale: float = 1000.0  # depth PNG units per metre

    @property
    def T_cam_world(self) -> np.ndarray:
        """World -> camera transform (inverse of the rigid pose)."""
        R = self.T_world_cam[:3, :3]
        t = self.T_world_cam[:3, 3]
        out = np.eye(4)
        out[:3, :3] = R.T
        out[:3, 3] = -R.T @ t
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON form used in cameras.json."""
        return {
            "name": self.name,
            "width": int(self.width),
            "height": int(self.height),
            "K": np.asarray(self.K, dtype=float).tolist(),
            "T_world_cam": np.asarray(self.T_world_cam, dtype=float).tolist(),
            "depth_scale": float(self.depth_scale),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], file: str | os.PathLike[str] = "<dict>") -> CameraInfo:
        """Parse and validate one camera entry; errors name `file` and the key."""
        return _parse_camera(d, str(file), 0)


@dataclass
class Snapshot:
    """A validated snapshot folder; images are decoded on first access."""

    path: Path
    cameras: list[CameraInfo]
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    _cache: dict[tuple[str, str], Any] = field(default_factory=dict, repr=False)

    @property
    def camera_names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def camera(self, name: str) -> CameraInfo:
        """The camera called `name` (KeyError when absent)."""
        for cam in self.cameras:
            if cam.name == name:
                return cam
        raise KeyError(f"{self.path / CAMERAS_FILE}: no camera named {name!r}")

    def _image_path(self, cam: str, kind: str) -> Path:
        self.camera(cam)
        return self.path / cam / f"{kind}.png"

    def rgb(self, cam: str) -> np.ndarray:
        """(H, W, 3) uint8 RGB image of camera `cam`."""
        key = (cam, "rgb")
        if key not in self._cache:
            img = _imread(self._image_path(cam, "rgb"))
            if img.ndim == 2:
                img = np.repeat(img[:, :, None], 3, axis=2)
            elif img.shape[2] == 4:
                img = img[:, :, :3]
            import cv2

            self._cache[key] = np.ascontiguousarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        return self._cache[key]

    def depth(self, cam: str) -> np.ndarray:
        """(H, W) float32 depth along the optical axis in metres; 0 = no measurement."""
        key = (cam, "depth")
        if key not in self._cache:
            path = self._image_path(cam, "depth")
            raw = _imread(path)
            if raw.dtype != np.uint16 or raw.ndim != 2:
                raise SnapshotError(path, f"depth must be 16-bit single channel, got {raw.dtype}")
            scale = self.camera(cam).depth_scale
            self._cache[key] = (raw.astype(np.float32) / np.float32(scale)).astype(np.float32)
        return self._cache[key]

    def mask(self, cam: str) -> np.ndarray | None:
        """(H, W) bool rope mask, or None when the camera has no mask.png."""
        path = self._image_path(cam, "mask")
        if not path.exists():
            return None
        key = (cam, "mask")
        if key not in self._cache:
            img = _imread(path)
            self._cache[key] = img.any(axis=2) if img.ndim == 3 else img > 0
        return self._cache[key]

    def has_masks(self) -> bool:
        """True when every camera has a mask.png."""
        return all((self.path / c.name / "mask.png").exists() for c in self.cameras)


def _imread(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SnapshotError(path, "cannot be decoded as an image")
    return img


def png_header(path: Path) -> tuple[int, int, int, int]:
    """(width, height, bit_depth, colour_type) from a PNG's IHDR chunk, without decoding it."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(33)
    except FileNotFoundError:
        raise SnapshotError(path, "missing file") from None
    except OSError as exc:
        raise SnapshotError(path, f"cannot be read: {exc}") from None
    if len(head) < 33 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise SnapshotError(path, "not a PNG file")
    width, height, bit_depth, colour = struct.unpack(">IIBB", head[16:26])
    return width, height, bit_depth, colour


def _matrix(rows: int, cols: int) -> Any:
    """A row-major rows x cols matrix of finite numbers (a flat list of rows*cols too)."""

    def flat_to_rows(v: Any) -> Any:
        if (
            isinstance(v, list)
            and len(v) == rows * cols
            and not any(isinstance(x, list) for x in v)
        ):
            return [v[i * cols : (i + 1) * cols] for i in range(rows)]
        return v

    def check(v: list[list[float]], info: ValidationInfo) -> list[list[float]]:
        arr = np.asarray(v, dtype=np.float64) if v and all(len(r) == len(v[0]) for r in v) else None
        shape = arr.shape if arr is not None else (len(v), "ragged")
        if arr is None or arr.shape != (rows, cols):
            raise ValueError(f"{info.field_name} must be {rows}x{cols}, got shape {shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{info.field_name} contains NaN or infinity")
        return v

    rows_schema = {"type": "array", "items": {"type": "number"}, "minItems": cols, "maxItems": cols}
    schema = {"type": "array", "items": rows_schema, "minItems": rows, "maxItems": rows}
    return Annotated[
        list[list[float]],
        BeforeValidator(flat_to_rows),
        AfterValidator(check),
        WithJsonSchema(schema),
    ]


class CameraDoc(BaseModel):
    """One camera entry of cameras.json (extra keys are kept and ignored)."""

    model_config = ConfigDict(extra="allow", strict=True)

    name: Annotated[str, Field(pattern=_CAM_NAME.pattern)]
    width: Annotated[int, Field(gt=0), BeforeValidator(integral)]
    height: Annotated[int, Field(gt=0), BeforeValidator(integral)]
    K: _matrix(3, 3) = Field(description="OpenCV intrinsics, row-major")
    T_world_cam: _matrix(4, 4) = Field(description="camera -> world rigid pose, row-major")
    depth_scale: Annotated[float, Field(gt=0, allow_inf_nan=False)] = Field(
        1000.0, description="depth PNG units per metre"
    )

    @model_validator(mode="after")
    def _geometry(self) -> CameraDoc:
        if ".." in self.name:
            raise ValueError(f"name {self.name!r} is not a valid camera/folder name")
        K, T = np.asarray(self.K), np.asarray(self.T_world_cam)
        if not np.allclose(K[2], [0.0, 0.0, 1.0], atol=1e-9):
            raise ValueError(f"K's last row must be [0, 0, 1], got {K[2].tolist()}")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError("K focal lengths fx, fy must be positive")
        if abs(K[1, 0]) > 1e-9 or abs(K[2, 0]) > 1e-9:
            raise ValueError("K must be upper triangular")
        if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
            raise ValueError(f"T_world_cam's last row must be [0, 0, 0, 1], got {T[3].tolist()}")
        R = T[:3, :3]
        det = float(np.linalg.det(R))
        if abs(det) < 1e-6:
            raise ValueError(f"T_world_cam is not invertible (det(R) = {det:.3g})")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-4) or det < 0:
            raise ValueError("T_world_cam's rotation is not orthonormal (not a rigid pose)")
        return self

    def camera(self) -> CameraInfo:
        return CameraInfo(
            self.name,
            self.width,
            self.height,
            np.asarray(self.K, dtype=np.float64),
            np.asarray(self.T_world_cam, dtype=np.float64),
            float(self.depth_scale),
        )


def _up_vector(v: list[float]) -> list[float]:
    if len(v) != 3 or np.linalg.norm(v) < 1e-9 or not np.all(np.isfinite(v)):
        raise ValueError(f"up must be a non-zero 3-vector, got {v!r}")
    return v


class CamerasDoc(BaseModel):
    """cameras.json: the calibrated views of a snapshot, in the world frame (z up)."""

    model_config = ConfigDict(extra="allow", strict=True)

    frame: Literal["world"] = "world"
    up: Annotated[list[float], AfterValidator(_up_vector)] = [0.0, 0.0, 1.0]
    cameras: Annotated[list[CameraDoc], Field(min_length=1, max_length=MAX_CAMERAS)]

    @model_validator(mode="after")
    def _unique_names(self) -> CamerasDoc:
        names = [c.name for c in self.cameras]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"duplicate camera names {sorted(dup)}")
        return self


_NUMBER = "{key} must be a number, got {input!r}"
CAMERA_TEMPLATES = {
    "name": "name {input!r} is not a valid camera/folder name",
    "width": "width must be a positive integer, got {input!r}",
    "height": "height must be a positive integer, got {input!r}",
    "K": "K is not a numeric matrix",
    "T_world_cam": "T_world_cam is not a numeric matrix",
    "depth_scale": {"greater_than": "depth_scale must be positive, got {input!r}", "*": _NUMBER},
    "frame": "frame must be 'world', got {input!r}",
    "up": "up must be a non-zero 3-vector, got {input!r}",
    "cameras": f"cameras must be a list of 1..{MAX_CAMERAS} cameras",
}


def _where_camera(loc: tuple, doc: Any, index: int | None = None) -> str:
    """ "camera 'left': " (or "cameras[2]: " before its name is known) for a problem inside a
    camera entry; nothing for the document's own keys."""
    if index is None:
        if len(loc) < 2 or loc[0] != "cameras" or not isinstance(loc[1], int):
            return ""
        index, entry = loc[1], doc["cameras"][loc[1]]
    else:
        entry = doc
    name = entry.get("name") if isinstance(entry, dict) else None
    if isinstance(name, str) and _CAM_NAME.match(name) and ".." not in name:
        return f"camera {name!r}: "
    return f"cameras[{index}]: "


def _parse_camera(d: Any, file: str, index: int) -> CameraInfo:
    if not isinstance(d, dict):
        raise SnapshotError(file, f"cameras[{index}] must be an object")
    where = functools.partial(_where_camera, index=index)
    doc = validate_doc(CameraDoc, d, file, CAMERA_TEMPLATES, where, error=SnapshotError)
    return doc.camera()


def parse_cameras_json(path: Path) -> tuple[list[CameraInfo], np.ndarray]:
    """Validate a cameras.json file; returns the cameras and the world up vector."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SnapshotError(path, "missing file") from None
    except UnicodeDecodeError as exc:
        raise SnapshotError(path, f"not UTF-8 text: {exc}") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SnapshotError(path, f"invalid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise SnapshotError(path, "top level must be a JSON object")
    if isinstance(doc.get("cameras"), list):
        for i, c in enumerate(doc["cameras"]):
            if not isinstance(c, dict):
                raise SnapshotError(path, f"cameras[{i}] must be an object")
    parsed = validate_doc(
        CamerasDoc, doc, path, CAMERA_TEMPLATES, _where_camera, error=SnapshotError
    )
    up = np.asarray(parsed.up, dtype=float)
    return [c.camera() for c in parsed.cameras], up / np.linalg.norm(up)


def _check_png(path: Path, cam: CameraInfo, kind: str) -> None:
    width, height, bits, colour = png_header(path)
    if (width, height) != (cam.width, cam.height):
        raise SnapshotError(
            path,
            f"{kind} image is {width}x{height} but cameras.json says {cam.width}x{cam.height}",
        )
    if kind == "depth":
        if bits != 16 or colour != 0:
            raise SnapshotError(
                path,
                f"depth must be a 16-bit single-channel PNG, got {bits}-bit "
                f"with {_COLOUR_CHANNELS.get(colour, '?')} channel(s)",
            )
    elif kind == "rgb":
        if bits != 8 or colour not in (0, 2, 6):
            raise SnapshotError(path, f"rgb must be an 8-bit RGB PNG, got {bits}-bit type {colour}")
    elif kind == "mask":
        if bits not in (1, 8) or colour not in (0, 2, 3, 6):
            raise SnapshotError(path, f"mask must be an 8-bit PNG, got {bits}-bit type {colour}")


def read_snapshot(path: str | os.PathLike[str]) -> Snapshot:
    """Open and validate a snapshot folder (cameras.json + per-camera PNG headers)."""
    root = Path(path)
    if not root.is_dir():
        raise SnapshotError(root, "snapshot folder does not exist")
    cameras, up = parse_cameras_json(root / CAMERAS_FILE)
    for cam in cameras:
        _check_png(root / cam.name / "rgb.png", cam, "rgb")
        _check_png(root / cam.name / "depth.png", cam, "depth")
        mask = root / cam.name / "mask.png"
        if mask.exists():
            _check_png(mask, cam, "mask")
    return Snapshot(root, cameras, up)


def _encode_png(img: np.ndarray, file: Path) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise SnapshotError(file, "PNG encoding failed")
    return buf.tobytes()


def write_snapshot(
    path: str | os.PathLike[str],
    cameras: list[CameraInfo],
    rgb: dict[str, np.ndarray],
    depth_m: dict[str, np.ndarray],
    mask: dict[str, np.ndarray] | None = None,
    up: tuple[float, float, float] = (0.0, 0.0, 1.0),
) -> Snapshot:
    """Write a snapshot folder: depth in metres is quantised to uint16 (non-finite/<=0 -> 0).

    Everything is validated before the first file is written; each file is written atomically.
    """
    import cv2

    root = Path(path)
    doc = {"frame": "world", "up": list(map(float, up)), "cameras": [c.to_dict() for c in cameras]}
    # Validate the camera list through the same parser the reader uses.
    checked = [
        _parse_camera(c.to_dict(), str(root / CAMERAS_FILE), i) for i, c in enumerate(cameras)
    ]
    if not 1 <= len(checked) <= MAX_CAMERAS:
        raise SnapshotError(root / CAMERAS_FILE, f"need 1..{MAX_CAMERAS} cameras")
    files: dict[Path, bytes] = {}
    for cam in checked:
        hw = (cam.height, cam.width)
        if cam.name not in rgb or cam.name not in depth_m:
            raise SnapshotError(
                root / cam.name, "rgb and depth images are required for each camera"
            )
        im = np.asarray(rgb[cam.name])
        if im.shape != (*hw, 3) or im.dtype != np.uint8:
            raise SnapshotError(
                root / cam.name / "rgb.png",
                f"rgb must be {hw + (3,)} uint8, got {im.shape} {im.dtype}",
            )
        files[root / cam.name / "rgb.png"] = _encode_png(
            cv2.cvtColor(np.ascontiguousarray(im), cv2.COLOR_RGB2BGR), root / cam.name / "rgb.png"
        )
        d = np.asarray(depth_m[cam.name], dtype=np.float64)
        if d.shape != hw:
            raise SnapshotError(root / cam.name / "depth.png", f"depth must be {hw}, got {d.shape}")
        q = np.where(np.isfinite(d) & (d > 0), np.rint(d * cam.depth_scale), 0.0)
        q[q > 65535] = 0  # out of the sensor's range -> no measurement
        files[root / cam.name / "depth.png"] = _encode_png(
            q.astype(np.uint16), root / cam.name / "depth.png"
        )
        if mask is not None and cam.name in mask:
            m = np.asarray(mask[cam.name])
            if m.shape != hw:
                raise SnapshotError(
                    root / cam.name / "mask.png", f"mask must be {hw}, got {m.shape}"
                )
            files[root / cam.name / "mask.png"] = _encode_png(
                (m > 0).astype(np.uint8) * 255, root / cam.name / "mask.png"
            )
    for file, data in files.items():
        atomic_write_bytes(file, data)
    atomic_write_json(root / CAMERAS_FILE, doc)
    return read_snapshot(root)


def store_snapshot(snapshot: Any, dest: Path) -> None:
    """Write a snapshot given as arrays (a dict, see `Dataset.add_demo`), a Snapshot or a
    snapshot folder into `dest` (validated first when it is read from a folder)."""
    if isinstance(snapshot, dict):
        write_snapshot(
            dest,
            snapshot["cameras"],
            snapshot["rgb"],
            snapshot["depth_m"],
            snapshot.get("mask"),
        )
        return
    snap = snapshot if isinstance(snapshot, Snapshot) else read_snapshot(snapshot)
    copy_snapshot(snap, dest)


def copy_snapshot(snap: Snapshot, dest: Path) -> None:
    """Copy a validated snapshot's files (cameras.json and each camera's PNGs) to `dest`."""
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(snap.path / "cameras.json", dest / "cameras.json")
    for cam in snap.cameras:
        (dest / cam.name).mkdir(exist_ok=True)
        for kind in ("rgb", "depth", "mask"):
            src = snap.path / cam.name / f"{kind}.png"
            if src.exists():
                shutil.copyfile(src, dest / cam.name / f"{kind}.png")
