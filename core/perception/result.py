"""What perception returns: particles, crossings, skeleton, fused cloud, diagnostics (JSON I/O)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from core.perception.skeleton import Crossing, Skeleton

FORMAT = "ropetwin-perception"
VERSION = 1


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
        """Write atomically (temp file + rename) so a reader never sees half a result."""
        from core.data.atomic import atomic_write_json

        return atomic_write_json(path, self.to_dict(include_cloud=include_cloud), indent=None)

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
        return cls.from_dict(d, source=str(p))
