"""What perception returns: particles, crossings, skeleton, fused cloud, diagnostics.

Stored as one JSON file plus, beside it, the fused cloud's arrays in `<stem>.cloud.npz` (the
JSON names it under "cloud": {"file", "n_points"}); files that hold the cloud as JSON lists
(before the npz) still read.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from zipfile import BadZipFile

import numpy as np

from core.perception.skeleton import Crossing, Skeleton

FORMAT = "ropetwin-perception"
VERSION = 1
CLOUD_SUFFIX = ".cloud.npz"


def cloud_path(json_path: str | os.PathLike[str]) -> Path:
    """Where the cloud arrays of the result at `json_path` are stored: `<stem>.cloud.npz`."""
    p = Path(json_path)
    return p.with_name(p.stem + CLOUD_SUFFIX)


@dataclass
class PointCloud:
    """A fused world-frame point cloud: points (P, 3) metres, colours (P, 3) in [0, 1]."""

    points: np.ndarray
    colours: np.ndarray

    def to_dict(self) -> dict:
        return {
            "points": np.round(np.asarray(self.points, dtype=float), 5).tolist(),
            "colours": np.round(np.asarray(self.colours, dtype=float), 3).tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict) -> PointCloud:
        pts = np.asarray(d.get("points", []), dtype=np.float64).reshape(-1, 3)
        cols = np.asarray(d.get("colours", []), dtype=np.float64).reshape(-1, 3)
        return cls(points=pts, colours=cols)

    def to_npz_bytes(self) -> bytes:
        """points and colours as float32 arrays of an .npz (no pickles)."""
        import io

        buf = io.BytesIO()
        np.savez(
            buf,
            points=np.asarray(self.points, dtype=np.float32).reshape(-1, 3),
            colours=np.asarray(self.colours, dtype=np.float32).reshape(-1, 3),
        )
        return buf.getvalue()

    @classmethod
    def from_npz(cls, path: Path, n_points: int) -> PointCloud:
        """Read `to_npz_bytes`' file; ValueError when it does not hold `n_points` points."""
        with np.load(path, allow_pickle=False) as z:
            pts = np.asarray(z["points"], dtype=np.float64)
            cols = np.asarray(z["colours"], dtype=np.float64)
        if pts.shape != (n_points, 3) or cols.shape != (n_points, 3):
            raise ValueError(
                f"points {pts.shape} / colours {cols.shape}, the result says ({n_points}, 3)"
            )
        return cls(points=pts, colours=cols)


@dataclass
class Diagnostics:
    """Per-stage timings (ms), warnings a person should look at, and numbers behind decisions."""

    timings_ms: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "timings_ms": dict(self.timings_ms),
            "warnings": list(self.warnings),
            "info": self.info,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Diagnostics:
        return cls(
            timings_ms={k: float(v) for k, v in d.get("timings_ms", {}).items()},
            warnings=list(d.get("warnings", [])),
            info=dict(d.get("info", {})),
        )


@dataclass
class PerceptionResult:
    """Rope state from one snapshot: (N, 3) particles ordered end to end, and what led to them."""

    particles: np.ndarray
    crossings: list[Crossing]
    skeleton: Skeleton
    cloud: PointCloud
    diagnostics: Diagnostics

    def to_dict(self, include_cloud: bool = True) -> dict:
        return {
            "format": FORMAT,
            "version": VERSION,
            "particles": np.asarray(self.particles, dtype=float).tolist(),
            "crossings": [c.to_dict() for c in self.crossings],
            "skeleton": self.skeleton.to_dict(),
            "cloud": self.cloud.to_dict() if include_cloud else {"points": [], "colours": []},
            "diagnostics": self.diagnostics.to_dict(),
        }

    def to_json(self, path: str | os.PathLike[str], include_cloud: bool = True) -> Path:
        """Write the JSON and, with the cloud, `<stem>.cloud.npz` beside it, each atomically
        (temp file + rename; the cloud first) so a reader never sees half a result."""
        from core.data.atomic import atomic_write_bytes, atomic_write_json

        doc = self.to_dict(include_cloud=False)
        if include_cloud:
            npz = cloud_path(path)
            atomic_write_bytes(npz, self.cloud.to_npz_bytes())
            doc["cloud"] = {"file": npz.name, "n_points": int(len(self.cloud.points))}
        return atomic_write_json(path, doc, indent=None)

    @classmethod
    def from_dict(cls, d: dict, source: str = "<dict>") -> PerceptionResult:
        from core.perception.errors import PerceptionError

        if not isinstance(d, dict):
            raise PerceptionError(
                "load", f"top level must be an object, got {type(d).__name__}", source
            )
        if d.get("format") != FORMAT:
            raise PerceptionError(
                "load", f"not a {FORMAT} file (format={d.get('format')!r})", source
            )
        try:
            particles = np.asarray(d["particles"], dtype=np.float64)
            if particles.ndim != 2 or particles.shape[1] != 3:
                raise ValueError(f"particles must be (N, 3), got {particles.shape}")
            return cls(
                particles=particles,
                crossings=[Crossing.from_dict(c) for c in d.get("crossings", [])],
                skeleton=Skeleton.from_dict(d["skeleton"]),
                cloud=PointCloud.from_dict(d.get("cloud", {})),
                diagnostics=Diagnostics.from_dict(d.get("diagnostics", {})),
            )
        except (KeyError, ValueError, TypeError, AttributeError, IndexError) as exc:
            raise PerceptionError("load", f"bad or missing key: {exc}", source) from exc

    @classmethod
    def from_json(cls, path: str | os.PathLike[str]) -> PerceptionResult:
        from core.perception.errors import PerceptionError

        p = Path(path)
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:  # JSONDecodeError, UnicodeDecodeError
            raise PerceptionError("load", f"cannot read JSON: {exc}", str(p)) from exc
        cloud = d.get("cloud") if isinstance(d, dict) else None
        if isinstance(cloud, dict) and "file" in cloud:
            npz = cloud_path(p)
            if cloud["file"] != npz.name:
                raise PerceptionError(
                    "load", f"cloud.file must be {npz.name!r}, got {cloud['file']!r}", str(p)
                )
            try:
                loaded = PointCloud.from_npz(npz, int(cloud.get("n_points", -1)))
            except (OSError, ValueError, KeyError, TypeError, EOFError, BadZipFile) as exc:
                raise PerceptionError("load", f"cannot read the cloud: {exc}", str(npz)) from None
            except OverflowError:  # n_points: Infinity (json reads it)
                raise PerceptionError(
                    "load", f"cloud.n_points must be an integer, got {cloud['n_points']!r}", str(p)
                ) from None
            res = cls.from_dict({**d, "cloud": {}}, source=str(p))
            res.cloud = loaded
            return res
        return cls.from_dict(d, source=str(p))
