"""The demo store: a dataset folder of demos (metadata, snapshot, teleop, wrist video, derived).

Opening a dataset reads only dataset.json; listing reads only each demo's meta.json, so a
1,000-demo dataset lists without touching images. Demos are written into a hidden temp
folder and renamed into place, so a failed or killed write leaves nothing behind.
"""

from __future__ import annotations

import functools
import io
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
import uuid
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from core.data.atomic import atomic_write_bytes, atomic_write_json
from core.data.errors import NPZ_READ_ERRORS, DemoFormatError
from core.data.locking import file_lock
from core.data.snapshot import Snapshot, SnapshotError, read_snapshot, write_snapshot

if TYPE_CHECKING:
    from core.data.revisions import RevisionStore

__all__ = [
    "Dataset",
    "Demo",
    "DemoInfo",
    "DemoFormatError",
    "DemoNotFoundError",
    "SnapshotError",
    "validate_demo_id",
    "code_version",
]

FORMAT_NAME = "ropetwin-dataset"
FORMAT_VERSION = 1
DEFAULT_FPS = 30
_ID_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}$")
REVIEW_STATES = ("unreviewed", "reviewed", "rejected")


class DemoNotFoundError(LookupError):
    """The dataset has no demo with that id."""


def validate_demo_id(demo_id: str) -> str:
    """Return `demo_id` if it is a safe folder name ([A-Za-z0-9_.-], no '..'), else ValueError."""
    if not isinstance(demo_id, str) or not _ID_RE.match(demo_id) or ".." in demo_id:
        raise ValueError(
            f"invalid demo id {demo_id!r}: use 1-128 characters of [A-Za-z0-9_.-], "
            "not starting with '.' or '-', no '..'"
        )
    return demo_id


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """'ropetwin <version>' plus the short git commit when run from a checkout."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        ver = version("ropetwin")
    except PackageNotFoundError:
        ver = "unknown"
    root = Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        return f"ropetwin {ver}+g{sha}"
    except (OSError, subprocess.SubprocessError):
        return f"ropetwin {ver}"


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DemoFormatError(path, "missing file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DemoFormatError(path, f"invalid JSON: {exc}") from None


SUMMARY_FILE = "perception_summary.json"


@dataclass(frozen=True)
class PerceptionSummary:
    """What a demo list shows of a perception result: its warnings and crossing confidences."""

    warnings: list[str]
    n_crossings: int
    min_confidence: float  # 1.0 when there is no crossing


@dataclass(frozen=True)
class DemoInfo:
    """A demo's meta.json: what listing a dataset returns (no images read)."""

    id: str
    rope_id: str
    split: str
    fps: float = DEFAULT_FPS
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
        for key in ("id", "rope_id", "split"):
            if not isinstance(d.get(key), str):
                raise DemoFormatError(file, f"missing or non-string key {key!r}")
        known = {"id", "rope_id", "split", "fps", "source", "n_frames", "created"}
        try:
            return cls(
                id=d["id"],
                rope_id=d["rope_id"],
                split=d["split"],
                fps=float(d.get("fps", DEFAULT_FPS)),
                source=str(d.get("source", "real")),
                n_frames=int(d.get("n_frames", 0)),
                created=str(d.get("created", "")),
                extra={k: v for k, v in d.items() if k not in known},
            )
        except (TypeError, ValueError, OverflowError) as exc:  # e.g. "n_frames": [1] or inf
            raise DemoFormatError(file, f"bad fps/n_frames value: {exc}") from None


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
        fps: int = DEFAULT_FPS,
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
            "created": _now(),
        }
        (root / "demos").mkdir(parents=True, exist_ok=True)
        atomic_write_json(root / "dataset.json", doc)
        return cls(root, doc)

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> Dataset:
        """Open an existing dataset (reads dataset.json only)."""
        root = Path(path)
        file = root / "dataset.json"
        doc = _read_json(file)
        if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
            raise DemoFormatError(file, f"not a ropetwin dataset (format != {FORMAT_NAME!r})")
        if doc.get("version") != FORMAT_VERSION:
            raise DemoFormatError(file, f"unsupported version {doc.get('version')!r}")
        if not isinstance(doc.get("ropes", {}), dict) or not isinstance(
            doc.get("splits", {}), dict
        ):
            raise DemoFormatError(file, "'ropes' and 'splits' must be objects")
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
        return int(self._doc.get("fps", DEFAULT_FPS))

    @property
    def ropes(self) -> dict[str, dict[str, Any]]:
        """rope id -> RopeParams.to_dict() as stored."""
        return dict(self._doc["ropes"])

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

    def rope_params(self, rope_id: str):
        """The rope's core.sim RopeParams."""
        from core.sim.params import RopeParams

        if rope_id not in self._doc["ropes"]:
            raise KeyError(f"{self.path / 'dataset.json'}: unknown rope id {rope_id!r}")
        return RopeParams.from_dict(self._doc["ropes"][rope_id])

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
            e.name
            for e in os.scandir(self.demos_dir)
            if e.is_dir() and _ID_RE.match(e.name) and ".." not in e.name
        )

    def list_demos(self, split: str | None = None) -> list[DemoInfo]:
        """Every demo's DemoInfo (reads meta.json only), sorted by id; optionally one split."""
        out = []
        for demo_id in self.demo_ids():
            file = self.demos_dir / demo_id / "meta.json"
            if not file.exists():
                continue
            info = DemoInfo.from_dict(_read_json(file), file)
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
        return (
            isinstance(demo_id, str)
            and bool(_ID_RE.match(demo_id))
            and ".." not in demo_id
            and (self.demos_dir / demo_id / "meta.json").exists()
        )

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
        later_snapshots: {frame: snapshot (as `snapshot`)} -> snapshots/<frame>/.
        """
        from core.data.teleop import check_trajectory

        validate_demo_id(demo_id)
        if rope_id not in self._doc["ropes"]:
            raise ValueError(f"{self.path / 'dataset.json'}: unknown rope id {rope_id!r}")
        if not isinstance(split, str) or not _ID_RE.match(split):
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
        tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{demo_id}-", dir=self.demos_dir))
        try:
            if poses is not None:
                _write_npz(tmp / "teleop.npz", t=t, poses=poses)
            if teleop_raw is not None:
                raw = Path(teleop_raw)
                shutil.copyfile(raw, tmp / f"teleop_raw{raw.suffix.lower()}")
            if snapshot is not None:
                _store_snapshot(snapshot, tmp / "snapshot")
            if wrist:
                from core.data.video import write_mp4

                for cam, frames in wrist.items():
                    if not isinstance(cam, str) or not _ID_RE.match(cam):
                        raise ValueError(f"invalid wrist camera name {cam!r}")
                    frames = np.asarray(frames)
                    if poses is not None and len(frames) != n_frames:
                        raise DemoFormatError(
                            final / "wrist" / f"{cam}.mp4",
                            f"{len(frames)} frames but the trajectory has {n_frames}",
                        )
                    write_mp4(tmp / "wrist" / f"{cam}.mp4", frames, fps=self.fps)
            if wrist_cameras:
                from core.data.wrist_cameras import write_wrist_cameras

                write_wrist_cameras(tmp / "wrist" / "cameras.json", wrist_cameras)
            for frame, snap in (later_snapshots or {}).items():
                from core.data.later_snapshots import check_frame, later_snapshot_dir

                check_frame(frame, n_frames, final / "snapshots" / str(frame))
                _store_snapshot(snap, later_snapshot_dir(tmp, frame))
            for name, value in (ground_truth or {}).items():
                if not isinstance(name, str) or not _ID_RE.match(name):
                    raise ValueError(f"invalid ground-truth name {name!r}")
                if isinstance(value, np.ndarray):
                    atomic_write_bytes(tmp / "ground_truth" / f"{name}.npy", _npy_bytes(value))
                else:
                    atomic_write_json(tmp / "ground_truth" / f"{name}.json", _jsonable(value))
            info = DemoInfo(
                id=demo_id,
                rope_id=rope_id,
                split=split,
                fps=float(self.fps),
                source=source,
                n_frames=int(n_frames),
                created=_now(),
                extra=dict(meta or {}),
            )
            atomic_write_json(tmp / "meta.json", _jsonable(info.to_dict()))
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
            if final.exists():
                if not overwrite:
                    raise FileExistsError(f"{final}: demo already exists")
                trash = self.demos_dir / f".trash-{final.name}-{uuid.uuid4().hex[:8]}"
                os.rename(final, trash)
                os.rename(tmp, final)
                shutil.rmtree(trash, ignore_errors=True)
            else:
                os.rename(tmp, final)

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


class Demo:
    """One demo folder; every accessor reads lazily from disk."""

    def __init__(self, dataset: Dataset, path: Path) -> None:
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
            self._meta = DemoInfo.from_dict(_read_json(file), file)
        return self._meta

    def rope_params(self):
        """core.sim RopeParams of this demo's rope."""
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
        p = self.poses()
        return np.concatenate([p[1:], p[-1:]], axis=0)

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
            _write_npz(self.path / "teleop.npz", t=t, poses=poses)
            self._update_meta(n_frames=int(len(poses)))

    def set_snapshot(
        self, source: str | os.PathLike[str] | Snapshot, replace: bool = False
    ) -> None:
        """Validate a snapshot folder and copy it in as snapshot/ (all-or-nothing)."""
        snap = source if isinstance(source, Snapshot) else read_snapshot(source)
        if self.snapshot_dir.exists() and not replace:
            raise FileExistsError(f"{self.snapshot_dir}: demo already has a snapshot")
        tmp = Path(tempfile.mkdtemp(prefix=".tmp-snapshot-", dir=self.path))
        try:
            copy_snapshot(snap, tmp)
            read_snapshot(tmp)  # the copy must validate too
            with file_lock(self.path / ".lock"):
                if self.snapshot_dir.exists():
                    trash = self.path / f".trash-snapshot-{uuid.uuid4().hex[:8]}"
                    os.rename(self.snapshot_dir, trash)
                    shutil.rmtree(trash, ignore_errors=True)
                os.rename(tmp, self.snapshot_dir)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise

    def _update_meta(self, **changes: Any) -> None:
        file = self.path / "meta.json"
        doc = _read_json(file)
        doc.update(_jsonable(changes))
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
        if not _ID_RE.match(cam):
            raise ValueError(f"invalid wrist camera name {cam!r}")
        return self.path / "wrist" / f"{cam}.mp4"

    def wrist_frames(self, cam: str) -> np.ndarray:
        """(T, H, W, 3) uint8 RGB frames of wrist camera `cam` (decoded now)."""
        from core.data.video import read_mp4

        return read_mp4(self.wrist_path(cam))

    def ground_truth(self, name: str) -> Any:
        """ground_truth/<name>.npy (ndarray) or <name>.json; None when absent."""
        if not _ID_RE.match(name):
            raise ValueError(f"invalid ground-truth name {name!r}")
        npy = self.path / "ground_truth" / f"{name}.npy"
        if npy.exists():
            return np.load(npy, allow_pickle=False)
        js = self.path / "ground_truth" / f"{name}.json"
        return _read_json(js) if js.exists() else None

    # -- derived -------------------------------------------------------------------------
    @property
    def derived_dir(self) -> Path:
        return self.path / "derived"

    def perception(self):
        """The derived PerceptionResult (derived/perception.json), or None before processing."""
        file = self.derived_dir / "perception.json"
        if not file.exists():
            return None
        from core.perception import PerceptionError, PerceptionResult

        try:
            return PerceptionResult.from_json(file)
        except PerceptionError as exc:  # a broken derived file is bad data (REST 422)
            raise DemoFormatError(file, exc.reason) from None

    def perception_summary(self) -> PerceptionSummary | None:
        """Warnings and crossing confidences of derived/perception.json, without its cloud.

        Listing a dataset needs only these, and perception.json (~0.5 MB with the cloud) is
        slow to parse by the hundred, so they are kept in derived/perception_summary.json,
        tied to the perception file's size and mtime: a newer perception is read again.
        """
        key = self._perception_key()
        if key is None:
            return None
        try:
            doc = json.loads((self.derived_dir / SUMMARY_FILE).read_text())
            if doc.get("key") == key:
                return PerceptionSummary(
                    warnings=[str(w) for w in doc["warnings"]],
                    n_crossings=int(doc["n_crossings"]),
                    min_confidence=float(doc["min_confidence"]),
                )
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            pass  # missing, stale or unreadable: read the perception itself
        res = self.perception()
        return None if res is None else self._save_summary(res, key)

    def write_perception_summary(self, result: Any) -> PerceptionSummary:
        """Cache the summary of `result`, just written to derived/perception.json (so the
        first demo list need not parse it back)."""
        return self._save_summary(result, self._perception_key())

    def _perception_key(self) -> list[int] | None:
        try:
            st = (self.derived_dir / "perception.json").stat()
        except FileNotFoundError:
            return None
        return [st.st_size, st.st_mtime_ns]

    def _save_summary(self, res: Any, key: list[int] | None) -> PerceptionSummary:
        conf = [float(c.confidence) for c in res.crossings]
        out = PerceptionSummary(
            warnings=list(res.diagnostics.warnings),
            n_crossings=len(conf),
            min_confidence=min(conf, default=1.0),
        )
        if key is not None:
            try:
                atomic_write_json(self.derived_dir / SUMMARY_FILE, {"key": key, **asdict(out)})
            except OSError:
                pass  # read-only or full disk: the summary is a cache, the listing still works
        return out

    def playback(self):
        """The derived PlaybackResult (derived/playback.npz), or None before processing."""
        file = self.derived_dir / "playback.npz"
        if not file.exists():
            return None
        from core.sim.playback import PlaybackResult

        return PlaybackResult.load(file)

    def playback_particles(self) -> np.ndarray | None:
        """(T, N, 3) particles of derived/playback.npz without importing core.sim; or None."""
        file = self.derived_dir / "playback.npz"
        if not file.exists():
            return None
        with np.load(file) as z:
            if "particles" not in z:
                raise DemoFormatError(file, "missing array 'particles'")
            return z["particles"]

    def provenance(self) -> dict[str, Any]:
        """derived/provenance.json: {stage: {"code_version", "time", "revision", "params", ...}}."""
        file = self.derived_dir / "provenance.json"
        return _read_json(file) if file.exists() else {}

    def record_provenance(
        self,
        stage: str,
        params: dict[str, Any] | None = None,
        revision: int | None = None,
        **extra: Any,
    ) -> None:
        """Record which code, parameters and revision produced derived/<stage> output."""
        with file_lock(self.path / ".lock"):
            doc = self.provenance()
            doc[stage] = _jsonable(
                {
                    "code_version": code_version(),
                    "time": _now(),
                    "revision": revision,
                    "params": params or {},
                    **extra,
                }
            )
            atomic_write_json(self.derived_dir / "provenance.json", doc)

    def revisions(self) -> RevisionStore:
        """This demo's append-only corrections."""
        from core.data.revisions import RevisionStore

        return RevisionStore(self.path)

    def current_particles0(self) -> np.ndarray:
        """(N,3) initial rope state: the latest revision's particles, else derived perception."""
        latest = self.revisions().latest()
        if latest is not None:
            return latest.particles
        file = self.derived_dir / "perception.json"
        if not file.exists():
            raise DemoFormatError(file, "no revision and no perception result yet (run processing)")
        doc = _read_json(file)
        if not isinstance(doc, dict) or "particles" not in doc:
            raise DemoFormatError(file, "missing key 'particles'")
        arr = np.asarray(doc["particles"], dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise DemoFormatError(file, f"particles must be (N, 3), got {arr.shape}")
        return arr

    # -- review ----------------------------------------------------------------------------
    def review(self) -> dict[str, Any]:
        """review.json: {"state": unreviewed|reviewed|rejected, "by", "time"}."""
        file = self.path / "review.json"
        if not file.exists():
            return {"state": "unreviewed", "by": None, "time": None}
        return _read_json(file)

    def set_review(self, state: str, by: str) -> dict[str, Any]:
        """Mark the demo reviewed / rejected / unreviewed (atomic)."""
        if state not in REVIEW_STATES:
            raise ValueError(f"review state must be one of {REVIEW_STATES}, got {state!r}")
        doc = {"state": state, "by": str(by), "time": _now()}
        atomic_write_json(self.path / "review.json", doc)
        return doc

    def __repr__(self) -> str:
        return f"Demo({self.id!r})"


# -- helpers -------------------------------------------------------------------------------
def _rope_dict(params: Any) -> dict[str, Any]:
    if hasattr(params, "to_dict"):
        return _jsonable(params.to_dict())
    if isinstance(params, dict):
        return _jsonable(params)
    raise TypeError(f"rope parameters must be RopeParams or a dict, got {type(params).__name__}")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if hasattr(obj, "to_dict"):
        return _jsonable(obj.to_dict())
    return obj


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def _write_npz(path: Path, **arrays: np.ndarray) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def _store_snapshot(snapshot: Any, dest: Path) -> None:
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
