"""One demo of a dataset: its meta.json (DemoInfo) and a `Demo` that reads its files lazily.

A demo folder holds raw inputs (snapshot/, teleop.npz, wrist/*.mp4, ground_truth/), derived
files (derived/, read and written by their owners: core.perception, core.sim, core.pipeline),
corrections (revisions/, core.data.revisions) and the review state (review.json).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Any, Protocol

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field

from core.data.atomic import atomic_write_bytes, atomic_write_json, make_temp_dir, replace_dir
from core.data.conventions import FPS, actions_from_poses, is_valid_name
from core.data.errors import NPZ_READ_ERRORS, DemoFormatError
from core.data.files import read_json, write_npz
from core.data.jsonable import to_jsonable
from core.data.locking import file_lock
from core.data.provenance import read_provenance
from core.data.provenance import record_provenance as _record_provenance
from core.data.review import read_review, write_review
from core.data.revisions import RevisionStore
from core.data.rope_params import RopeParams
from core.data.snapshot import Snapshot, copy_snapshot, read_snapshot
from core.data.validation import integral, validate_doc


class DatasetView(Protocol):
    """What a Demo needs of its dataset (core.data.store.Dataset)."""

    path: Path

    @property
    def fps(self) -> int: ...

    def rope_params(self, rope_id: str, version: int | None = None) -> RopeParams: ...

    def rope_version(self, rope_id: str) -> int: ...


@dataclass(frozen=True)
class DemoInfo:
    """A demo's meta.json: what listing a dataset returns (no images read)."""

    id: str
    rope_id: str
    split: str
    fps: float = FPS
    source: str = "real"  # "real" | "synthetic" | "teleop-import" | ...
    n_frames: int = 0
    created: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        extra = d.pop("extra")
        return {**extra, **d}

    @classmethod
    def from_dict(cls, d: dict[str, Any], file: str | os.PathLike[str] = "meta.json") -> DemoInfo:
        if not isinstance(d, dict):
            raise DemoFormatError(file, "meta.json must be a JSON object")
        doc = validate_doc(MetaDoc, d, file, META_TEMPLATES)
        return cls(
            id=doc.id,
            rope_id=doc.rope_id,
            split=doc.split,
            fps=doc.fps,
            source=doc.source,
            n_frames=doc.n_frames,
            created=doc.created,
            extra=dict(doc.model_extra or {}),
        )


class MetaDoc(BaseModel):
    """A demo's meta.json (what listing a dataset reads); extra keys are kept as DemoInfo.extra."""

    model_config = ConfigDict(extra="allow", strict=True)

    id: str
    rope_id: str
    split: str
    fps: Annotated[float, Field(gt=0, allow_inf_nan=False)] = float(FPS)
    source: str = Field("real", description="real | synthetic | teleop-import | snapshot-import")
    n_frames: Annotated[int, Field(ge=0), BeforeValidator(integral)] = Field(
        0, description="length of teleop.npz"
    )
    created: str = ""


META_TEMPLATES = {
    **{k: "missing or non-string key {key!r}" for k in ("id", "rope_id", "split")},
    **{k: "bad fps/n_frames value: {key} = {input!r}" for k in ("fps", "n_frames")},
    **{k: "{key} must be a string, got {input!r}" for k in ("source", "created")},
}


class Demo:
    """One demo folder; every accessor reads lazily from disk."""

    def __init__(self, dataset: DatasetView, path: Path) -> None:
        self.dataset = dataset
        self.path = path
        self._meta: DemoInfo | None = None

    @property
    def id(self) -> str:
        return self.path.name

    @property
    def meta(self) -> DemoInfo:
        if self._meta is None:
            file = self.path / "meta.json"
            self._meta = DemoInfo.from_dict(read_json(file), file)
        return self._meta

    def rope_params(self) -> RopeParams:
        """RopeParams of this demo's rope."""
        return self.dataset.rope_params(self.meta.rope_id)

    # -- raw inputs --------------------------------------------------------------------
    @property
    def snapshot_dir(self) -> Path:
        return self.path / "snapshot"

    def snapshot(self) -> Snapshot:
        """The validated snapshot (images decode lazily)."""
        return read_snapshot(self.snapshot_dir)

    def _teleop(self) -> dict[str, np.ndarray]:
        file = self.path / "teleop.npz"
        try:
            with np.load(file) as z:
                return {"t": z["t"], "poses": z["poses"]}
        except FileNotFoundError:
            raise DemoFormatError(file, "missing file") from None
        except KeyError as exc:
            raise DemoFormatError(file, f"missing array {exc}") from None
        except NPZ_READ_ERRORS as exc:
            raise DemoFormatError(file, f"not a readable NPZ file: {exc}") from None

    def poses(self) -> np.ndarray:
        """(T, 16) float64 gripper poses at the demo fps."""
        return self._teleop()["poses"]

    def times(self) -> np.ndarray:
        """(T,) seconds of each frame."""
        return self._teleop()["t"]

    def actions(self) -> np.ndarray:
        """(T, 16) ALOHA-style actions: poses[t+1], the last frame repeated."""
        return actions_from_poses(self.poses())

    def set_teleop(
        self, t: np.ndarray, poses: np.ndarray, raw: str | os.PathLike[str] | None = None
    ) -> None:
        """Store a (validated) trajectory at the demo fps; keep the raw file as teleop_raw.<ext>."""
        from core.data.teleop import check_trajectory

        t, poses = check_trajectory(t, poses, self.path / "teleop.npz")
        with file_lock(self.path / ".lock"):
            if raw is not None:
                raw = Path(raw)
                atomic_write_bytes(self.path / f"teleop_raw{raw.suffix.lower()}", raw.read_bytes())
            write_npz(self.path / "teleop.npz", t=t, poses=poses)
            self._update_meta(n_frames=int(len(poses)))

    def set_snapshot(
        self, source: str | os.PathLike[str] | Snapshot, replace: bool = False
    ) -> None:
        """Validate a snapshot folder and copy it in as snapshot/ (all-or-nothing)."""
        snap = source if isinstance(source, Snapshot) else read_snapshot(source)
        if self.snapshot_dir.exists() and not replace:
            raise FileExistsError(f"{self.snapshot_dir}: demo already has a snapshot")
        tmp = make_temp_dir(self.path, prefix=".tmp-snapshot-")
        try:
            copy_snapshot(snap, tmp)
            read_snapshot(tmp)  # the copy must validate too
            with file_lock(self.path / ".lock"):
                replace_dir(tmp, self.snapshot_dir)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def _update_meta(self, **changes: Any) -> None:
        file = self.path / "meta.json"
        doc = read_json(file)
        doc.update(to_jsonable(changes))
        atomic_write_json(file, doc)
        self._meta = None

    def wrist_cameras(self) -> list[str]:
        """Names of the stored wrist streams (wrist/<cam>.mp4), sorted."""
        d = self.path / "wrist"
        return (
            sorted(p.stem for p in d.glob("*.mp4") if not p.name.startswith("."))
            if d.is_dir()
            else []
        )

    def wrist_path(self, cam: str) -> Path:
        if not is_valid_name(cam):
            raise ValueError(f"invalid wrist camera name {cam!r}")
        return self.path / "wrist" / f"{cam}.mp4"

    def wrist_frames(self, cam: str) -> np.ndarray:
        """(T, H, W, 3) uint8 RGB frames of wrist camera `cam` (decoded now)."""
        from core.data.video import read_mp4

        return read_mp4(self.wrist_path(cam))

    def wrist_depth_cameras(self) -> list[str]:
        """Names of the stored wrist depth streams (wrist/<cam>_depth/), sorted."""
        from core.data.wrist_depth import depth_cameras

        return depth_cameras(self.path / "wrist")

    def wrist_depth_path(self, cam: str) -> Path:
        """The folder of wrist camera `cam`'s 16-bit depth PNG frames (core.data.wrist_depth)."""
        from core.data.wrist_depth import depth_dir

        if not is_valid_name(cam):
            raise ValueError(f"invalid wrist camera name {cam!r}")
        return depth_dir(self.path / "wrist", cam)

    def wrist_depth(self, cam: str) -> np.ndarray:
        """(T, H, W) uint16 depth in millimetres of wrist camera `cam` (0 = no measurement),
        validated against the demo's frame count."""
        from core.data.wrist_depth import read_depth_frames

        return read_depth_frames(self.wrist_depth_path(cam), self.meta.n_frames or None)

    def ground_truth(self, name: str) -> Any:
        """ground_truth/<name>.npy (ndarray) or <name>.json; None when absent."""
        if not is_valid_name(name):
            raise ValueError(f"invalid ground-truth name {name!r}")
        npy = self.path / "ground_truth" / f"{name}.npy"
        if npy.exists():
            return np.load(npy, allow_pickle=False)
        js = self.path / "ground_truth" / f"{name}.json"
        return read_json(js) if js.exists() else None

    # -- derived -------------------------------------------------------------------------
    @property
    def derived_dir(self) -> Path:
        return self.path / "derived"

    def provenance(self) -> dict[str, Any]:
        """derived/provenance.json: {stage: {"code_version", "time", "revision", "params", ...}}."""
        return read_provenance(self.path)

    def record_provenance(
        self,
        stage: str,
        params: dict[str, Any] | None = None,
        revision: int | None = None,
        **extra: Any,
    ) -> None:
        """Record which code, parameters and revision produced derived/<stage> output."""
        _record_provenance(self.path, stage, params=params, revision=revision, **extra)

    def revisions(self) -> RevisionStore:
        """This demo's append-only corrections."""
        return RevisionStore(self.path)

    # -- review ----------------------------------------------------------------------------
    def review(self) -> dict[str, Any]:
        """review.json: {"state": unreviewed|reviewed|rejected, "by", "time"}."""
        return read_review(self.path)

    def set_review(self, state: str, by: str) -> dict[str, Any]:
        """Mark the demo reviewed / rejected / unreviewed (atomic)."""
        return write_review(self.path, state, by)

    def __repr__(self) -> str:
        return f"Demo({self.id!r})"
