"""The demo store: a dataset folder of demos (metadata, snapshot, teleop, wrist video, derived).

Opening a dataset reads only dataset.json; listing reads only each demo's meta.json, so a
1,000-demo dataset lists without touching images. Demos are written into a hidden temp
folder and renamed into place, so a failed or killed write leaves nothing behind.
"""

from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from core.data import rope_versions as versions
from core.data.atomic import atomic_write_bytes, atomic_write_json, make_temp_dir, replace_dir
from core.data.conventions import FPS, is_valid_name, validate_demo_id
from core.data.demo import Demo, DemoInfo
from core.data.errors import DemoFormatError
from core.data.files import npy_bytes, read_json, write_npz
from core.data.jsonable import to_jsonable
from core.data.locking import file_lock
from core.data.provenance import now
from core.data.rope_params import TEMPLATES as ROPE_TEMPLATES
from core.data.rope_params import RopeParams
from core.data.snapshot import Snapshot, SnapshotError, store_snapshot
from core.data.validation import validate_doc

__all__ = [
    "Dataset",
    "Demo",
    "DemoInfo",
    "DemoFormatError",
    "DemoNotFoundError",
    "SnapshotError",
]

FORMAT_NAME = "ropetwin-dataset"
FORMAT_VERSION = 1


class DatasetDoc(BaseModel):
    """dataset.json: the dataset's identity, frame rate, rope types and split lists."""

    model_config = ConfigDict(extra="allow")  # strict per field: a rope is read from a dict

    format: Literal["ropetwin-dataset"]
    version: Literal[1]
    name: Annotated[str, Field(strict=True)] = ""
    fps: Annotated[int, Field(gt=0, strict=True)] = FPS
    created: Annotated[str, Field(strict=True)] = ""
    ropes: dict[str, RopeParams] = Field({}, description="rope id -> RopeParams")
    splits: Annotated[dict[str, list[str]], Field(strict=True)] = Field(
        {}, description="split name -> demo ids"
    )
    rope_versions: Annotated[dict[str, Annotated[int, Field(ge=0)]], Field(strict=True)] = Field(
        {}, description="rope id -> its current parameter version (absent: 0, the nominal one)"
    )


DATASET_TEMPLATES = {
    "version": "unsupported version {input!r}",
    "ropes": "'ropes' and 'splits' must be objects",
    "splits": "'ropes' and 'splits' must be objects",
    "fps": "fps must be a positive integer, got {input!r}",
    "name": "name must be a string, got {input!r}",
    **ROPE_TEMPLATES,
}


def _where_rope(loc: tuple, doc: Any) -> str:
    return f"rope {loc[1]!r}: " if len(loc) > 1 and loc[0] == "ropes" else ""


class DemoNotFoundError(LookupError):
    """The dataset has no demo with that id."""


class Dataset:
    """A dataset folder: dataset.json (name, fps, ropes, splits) and demos/<id>/."""

    def __init__(self, path: Path, doc: dict[str, Any]) -> None:
        self.path = path
        self._doc = doc

    # -- creation / opening -------------------------------------------------------------
    @classmethod
    def create(
        cls,
        path: str | os.PathLike[str],
        name: str | None = None,
        ropes: dict[str, Any] | None = None,
        fps: int = FPS,
        exist_ok: bool = False,
    ) -> Dataset:
        """Create an empty dataset; `ropes` maps rope id -> RopeParams (or its to_dict())."""
        root = Path(path)
        if (root / "dataset.json").exists():
            if not exist_ok:
                raise FileExistsError(f"{root / 'dataset.json'}: dataset already exists")
            ds = cls.open(root)
            for rope_id, params in (ropes or {}).items():
                ds.set_rope(rope_id, params)
            return ds
        doc = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "name": name or root.name,
            "fps": fps,
            "ropes": {k: _rope_dict(v) for k, v in (ropes or {}).items()},
            "splits": {},
            "created": now(),
        }
        (root / "demos").mkdir(parents=True, exist_ok=True)
        atomic_write_json(root / "dataset.json", doc)
        return cls(root, doc)

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Dataset:
        """Open an existing dataset (reads dataset.json only)."""
        root = Path(path)
        file = root / "dataset.json"
        doc = read_json(file)
        if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
            raise DemoFormatError(file, f"not a ropetwin dataset (format != {FORMAT_NAME!r})")
        validate_doc(DatasetDoc, doc, file, DATASET_TEMPLATES, _where_rope)
        doc.setdefault("ropes", {})
        doc.setdefault("splits", {})
        return cls(root, doc)

    def reload(self) -> None:
        """Re-read dataset.json (other processes may have added demos)."""
        self._doc = Dataset.open(self.path)._doc

    # -- properties ------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return str(self._doc.get("name", self.path.name))

    @property
    def fps(self) -> int:
        return int(self._doc.get("fps", FPS))

    @property
    def ropes(self) -> dict[str, dict[str, Any]]:
        """rope id -> RopeParams.to_dict() as stored."""
        return dict(self._doc["ropes"])

    @property
    def created(self) -> str:
        return str(self._doc.get("created", ""))

    @property
    def splits(self) -> dict[str, list[str]]:
        """split name -> demo ids, as recorded in dataset.json."""
        return {k: list(v) for k, v in self._doc["splits"].items()}

    @property
    def demos_dir(self) -> Path:
        return self.path / "demos"

    @property
    def runs_dir(self) -> Path:
        return self.path / "runs"

    def rope_params(self, rope_id: str, version: int | None = None) -> RopeParams:
        """The rope's RopeParams: its current version (`version` None), the nominal one (0) or
        any stored version (core.data.rope_versions)."""
        self._check_rope(rope_id)
        version = self.rope_version(rope_id) if version is None else version
        if version == versions.NOMINAL:
            return RopeParams.from_dict(self._doc["ropes"][rope_id])
        return versions.read_version(self.path, rope_id, version).params

    def rope_version(self, rope_id: str) -> int:
        """The number of the rope's current parameter version (0: the nominal parameters)."""
        self._check_rope(rope_id)
        return int(self._doc.get("rope_versions", {}).get(rope_id, versions.NOMINAL))

    def rope_versions(self, rope_id: str) -> list[versions.RopeVersion]:
        """Every version of the rope's parameters, the nominal one (0) first."""
        nominal = versions.RopeVersion(0, self.rope_params(rope_id, 0), self.created)
        return [nominal] + [
            versions.read_version(self.path, rope_id, n)
            for n in versions.version_numbers(self.path, rope_id)
        ]

    def add_rope_version(
        self,
        rope_id: str,
        params: RopeParams,
        source: str = "fit-rope",
        info: dict[str, Any] | None = None,
        make_current: bool = True,
    ) -> versions.RopeVersion:
        """Append a new version of the rope's parameters (checked against the physical range)
        and, by default, make it current; earlier versions are never changed."""
        self._check_rope(rope_id)
        if not isinstance(params, RopeParams):
            raise TypeError(f"params must be RopeParams, got {type(params).__name__}")
        ver = versions.append_version(
            self.path, rope_id, params, self.rope_version(rope_id), source, info
        )
        if make_current:
            self.set_rope_version(rope_id, ver.number)
        return ver

    def set_rope_version(self, rope_id: str, number: int) -> None:
        """Make version `number` of the rope current (it must exist)."""
        self._check_rope(rope_id)
        if number != versions.NOMINAL:
            versions.read_version(self.path, rope_id, int(number))  # exists and reads
        with self._locked_doc() as doc:
            doc.setdefault("rope_versions", {})[rope_id] = int(number)

    def _check_rope(self, rope_id: str) -> None:
        if rope_id not in self._doc["ropes"]:
            known = ", ".join(sorted(self._doc["ropes"])) or "none"
            raise KeyError(
                f"{self.path / 'dataset.json'}: unknown rope id {rope_id!r} (ropes: {known})"
            )

    def set_rope(self, rope_id: str, params: Any) -> None:
        """Add or replace a rope's parameters in dataset.json."""
        with self._locked_doc() as doc:
            doc["ropes"][rope_id] = _rope_dict(params)

    # -- demos -----------------------------------------------------------------------------
    def demo_ids(self) -> list[str]:
        """Sorted ids of the demo folders present (hidden temp folders skipped)."""
        if not self.demos_dir.is_dir():
            return []
        return sorted(
            e.name for e in os.scandir(self.demos_dir) if e.is_dir() and is_valid_name(e.name)
        )

    def list_demos(self, split: str | None = None) -> list[DemoInfo]:
        """Every demo's DemoInfo (reads meta.json only), sorted by id; optionally one split."""
        out = []
        for demo_id in self.demo_ids():
            file = self.demos_dir / demo_id / "meta.json"
            if not file.exists():
                continue
            info = DemoInfo.from_dict(read_json(file), file)
            if info.id != demo_id:  # the folder is the id every lookup uses
                raise DemoFormatError(file, f"id {info.id!r} does not match its folder {demo_id!r}")
            if split is None or info.split == split:
                out.append(info)
        return out

    def demo(self, demo_id: str) -> Demo:
        """Open one demo (validates the id; DemoNotFoundError when absent)."""
        validate_demo_id(demo_id)
        path = self.demos_dir / demo_id
        if not (path / "meta.json").exists():
            raise DemoNotFoundError(f"{self.path}: no demo {demo_id!r}")
        # A symlinked demo (or revisions/derived folder) leading out of the dataset would let
        # corrections be written anywhere: refuse it.
        root = self.path.resolve()
        for sub in (path, path / "revisions", path / "derived"):
            if not sub.resolve().is_relative_to(root):
                raise DemoFormatError(sub, "is a link leading outside the dataset folder")
        return Demo(self, path)

    def __contains__(self, demo_id: object) -> bool:
        return is_valid_name(demo_id) and (self.demos_dir / demo_id / "meta.json").exists()

    def __len__(self) -> int:
        return len(self.demo_ids())

    def __iter__(self):
        for demo_id in self.demo_ids():
            if (self.demos_dir / demo_id / "meta.json").exists():
                yield Demo(self, self.demos_dir / demo_id)

    def add_demo(
        self,
        demo_id: str,
        rope_id: str,
        split: str,
        source: str,
        poses: np.ndarray | None,
        t: np.ndarray | None = None,
        snapshot: str | os.PathLike[str] | Snapshot | dict[str, Any] | None = None,
        wrist: dict[str, np.ndarray] | None = None,
        ground_truth: dict[str, Any] | None = None,
        teleop_raw: str | os.PathLike[str] | None = None,
        meta: dict[str, Any] | None = None,
        overwrite: bool = False,
        wrist_cameras: list[Any] | None = None,
        later_snapshots: dict[int, Any] | None = None,
        wrist_depth: dict[str, np.ndarray] | None = None,
    ) -> Demo:
        """Write one demo atomically (all-or-nothing) and record it in the split list.

        poses: (T,16) at the dataset fps; t: (T,) seconds (default arange(T)/fps).
        snapshot: a snapshot folder path or Snapshot (validated, copied), or a dict
            {"cameras": [CameraInfo], "rgb": {cam: HxWx3 uint8}, "depth_m": {cam: HxW},
            "mask": {cam: HxW} | None} written with write_snapshot.
        wrist: {cam: (T,H,W,3) uint8} stored as wrist/<cam>.mp4 at the dataset fps.
        ground_truth: {name: ndarray -> ground_truth/<name>.npy, other -> <name>.json}.
        teleop_raw: the original teleop file, kept as teleop_raw.<ext>.
        meta: extra keys stored in meta.json.
        wrist_cameras: core.data.wrist_cameras.WristCamera calibration -> wrist/cameras.json.
        wrist_depth: {cam: (T,H,W) uint16 mm} -> wrist/<cam>_depth/NNNNNN.png (16-bit PNGs).
        later_snapshots: {frame: snapshot (as `snapshot`)} -> snapshots/<frame>/.
        """
        from core.data.teleop import check_trajectory

        validate_demo_id(demo_id)
        if rope_id not in self._doc["ropes"]:
            raise ValueError(f"{self.path / 'dataset.json'}: unknown rope id {rope_id!r}")
        if not is_valid_name(split):
            raise ValueError(f"invalid split name {split!r}")
        final = self.demos_dir / demo_id
        if final.exists() and not overwrite:
            raise FileExistsError(f"{final}: demo already exists")
        if poses is not None:
            poses = np.asarray(poses)
            if t is None:
                t = np.arange(len(poses), dtype=np.float64) / self.fps
            t, poses = check_trajectory(t, poses, f"{final / 'teleop.npz'} (poses)")
        n_frames = 0 if poses is None else len(poses)

        self.demos_dir.mkdir(parents=True, exist_ok=True)
        tmp = make_temp_dir(self.demos_dir, prefix=f".tmp-{demo_id}-")
        try:
            if poses is not None:
                write_npz(tmp / "teleop.npz", t=t, poses=poses)
            if teleop_raw is not None:
                raw = Path(teleop_raw)
                shutil.copyfile(raw, tmp / f"teleop_raw{raw.suffix.lower()}")
            if snapshot is not None:
                store_snapshot(snapshot, tmp / "snapshot")
            if wrist:
                from core.data.video import write_mp4

                for cam, frames in wrist.items():
                    if not is_valid_name(cam):
                        raise ValueError(f"invalid wrist camera name {cam!r}")
                    frames = np.asarray(frames)
                    if poses is not None and len(frames) != n_frames:
                        raise DemoFormatError(
                            final / "wrist" / f"{cam}.mp4",
                            f"{len(frames)} frames but the trajectory has {n_frames}",
                        )
                    write_mp4(tmp / "wrist" / f"{cam}.mp4", frames, fps=self.fps)
            for cam, depth in (wrist_depth or {}).items():
                from core.data.wrist_depth import depth_dir, write_depth_frames

                if not is_valid_name(cam):
                    raise ValueError(f"invalid wrist camera name {cam!r}")
                if poses is not None and len(depth) != n_frames:
                    raise DemoFormatError(
                        depth_dir(final / "wrist", cam),
                        f"{len(depth)} depth frames but the trajectory has {n_frames}",
                    )
                write_depth_frames(depth_dir(tmp / "wrist", cam), np.asarray(depth))
            if wrist_cameras:
                from core.data.wrist_cameras import write_wrist_cameras

                write_wrist_cameras(tmp / "wrist" / "cameras.json", wrist_cameras)
            for frame, snap in (later_snapshots or {}).items():
                from core.data.later_snapshots import check_frame, later_snapshot_dir

                check_frame(frame, n_frames, final / "snapshots" / str(frame))
                store_snapshot(snap, later_snapshot_dir(tmp, frame))
            for name, value in (ground_truth or {}).items():
                if not is_valid_name(name):
                    raise ValueError(f"invalid ground-truth name {name!r}")
                if isinstance(value, np.ndarray):
                    atomic_write_bytes(tmp / "ground_truth" / f"{name}.npy", npy_bytes(value))
                else:
                    atomic_write_json(tmp / "ground_truth" / f"{name}.json", to_jsonable(value))
            info = DemoInfo(
                id=demo_id,
                rope_id=rope_id,
                split=split,
                fps=float(self.fps),
                source=source,
                n_frames=int(n_frames),
                created=now(),
                extra=dict(meta or {}),
            )
            atomic_write_json(tmp / "meta.json", to_jsonable(info.to_dict()))
            self._install(tmp, final, overwrite)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        with self._locked_doc() as doc:
            for ids in doc["splits"].values():
                if demo_id in ids:
                    ids.remove(demo_id)
            doc["splits"].setdefault(split, [])
            doc["splits"][split] = sorted({*doc["splits"][split], demo_id})
        return Demo(self, final)

    def remove_demo(self, demo_id: str) -> None:
        """Delete a demo folder and drop it from the split lists."""
        demo = self.demo(demo_id)
        trash = self.demos_dir / f".trash-{demo_id}-{uuid.uuid4().hex[:8]}"
        os.rename(demo.path, trash)
        shutil.rmtree(trash, ignore_errors=True)
        with self._locked_doc() as doc:
            for ids in doc["splits"].values():
                if demo_id in ids:
                    ids.remove(demo_id)

    def _install(self, tmp: Path, final: Path, overwrite: bool) -> None:
        with file_lock(self.path / ".lock"):
            if final.exists() and not overwrite:
                raise FileExistsError(f"{final}: demo already exists")
            replace_dir(tmp, final)

    class _DocLock:
        def __init__(self, ds: Dataset) -> None:
            self.ds = ds
            self._cm = file_lock(ds.path / ".lock")

        def __enter__(self) -> dict[str, Any]:
            self._cm.__enter__()
            self.ds._doc = Dataset.open(self.ds.path)._doc
            return self.ds._doc

        def __exit__(self, exc_type, exc, tb) -> None:
            try:
                if exc_type is None:
                    atomic_write_json(self.ds.path / "dataset.json", self.ds._doc)
            finally:
                self._cm.__exit__(exc_type, exc, tb)

    def _locked_doc(self) -> Dataset._DocLock:
        """Read-modify-write dataset.json under the dataset's inter-process lock."""
        return Dataset._DocLock(self)

    def __repr__(self) -> str:
        return f"Dataset({str(self.path)!r}, name={self.name!r})"


# -- helpers -------------------------------------------------------------------------------
def _rope_dict(params: Any) -> dict[str, Any]:
    if hasattr(params, "to_dict"):
        return to_jsonable(params.to_dict())
    if isinstance(params, dict):
        return to_jsonable(params)
    raise TypeError(f"rope parameters must be RopeParams or a dict, got {type(params).__name__}")
