"""Append-only corrections of a demo: revisions/<NNNNNN>.json, atomic and file-locked.

A revision is a complete rope state (skeleton, crossings, particles) plus what changed; raw
data is never rewritten. Appending names the revision it was based on, so two people editing
the same demo never silently overwrite each other (StaleRevisionError -> HTTP 409).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field

from core.data.atomic import atomic_write_json
from core.data.errors import DemoFormatError
from core.data.jsonable import to_jsonable
from core.data.locking import file_lock
from core.data.provenance import code_version as current_code_version
from core.data.provenance import now
from core.data.validation import integral, validate_doc

_REV_RE = re.compile(r"^(\d{6})\.json$")


class StaleRevisionError(RuntimeError):
    """The revision an edit was based on is no longer the latest one."""

    def __init__(self, base: int | None, latest: int | None) -> None:
        self.base = base
        self.latest = latest
        super().__init__(f"stale base revision {base}: the latest revision is {latest}")

    def __reduce__(self):
        return (type(self), (self.base, self.latest))


@dataclass
class Revision:
    """One saved correction: the full corrected state and the list of edits that made it."""

    number: int
    base: int | None
    time: str
    author: str
    edits: list[dict[str, Any]]
    skeleton: np.ndarray  # (M, 3) ordered skeleton nodes
    crossings: list[dict[str, Any]]  # {"s_over", "s_under", "position", ...}
    particles: np.ndarray  # (N, 3)
    code_version: str
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.extra,
            "number": self.number,
            "base": self.base,
            "time": self.time,
            "author": self.author,
            "edits": self.edits,
            "skeleton": np.asarray(self.skeleton, dtype=float).tolist(),
            "crossings": self.crossings,
            "particles": np.asarray(self.particles, dtype=float).tolist(),
            "code_version": self.code_version,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], file: str | os.PathLike[str]) -> Revision:
        doc = validate_doc(RevisionDoc, d, file, REVISION_TEMPLATES)
        return cls(
            number=doc.number,
            base=doc.base,
            time=doc.time,
            author=doc.author,
            edits=doc.edits,
            skeleton=np.asarray(doc.skeleton, dtype=np.float64).reshape(-1, 3),
            crossings=doc.crossings,
            particles=np.asarray(doc.particles, dtype=np.float64).reshape(-1, 3),
            code_version=doc.code_version,
            extra=dict(doc.model_extra or {}),
        )


def _points(v: Any) -> Any:
    """A flat list of x, y, z triples is read as rows too (as numpy's reshape(-1, 3) did)."""
    if isinstance(v, list) and v and not any(isinstance(x, list) for x in v) and len(v) % 3 == 0:
        return [v[i : i + 3] for i in range(0, len(v), 3)]
    return v


def _rows_of_3(name: str, n: str) -> Any:
    """An after-validator: every row of `name` has 3 numbers (the error gives the shape)."""

    def check(v: list[list[float]]) -> list[list[float]]:
        if any(len(row) != 3 for row in v):
            same = all(len(r) == len(v[0]) for r in v)
            shape = (len(v), len(v[0])) if same else (len(v), "ragged")
            raise ValueError(f"{name} must be ({n}, 3), got {shape}")
        return v

    return AfterValidator(check)


Points = Annotated[list[list[float]], BeforeValidator(_points)]


class RevisionDoc(BaseModel):
    """revisions/<NNNNNN>.json: one complete corrected rope state and the edits that made it
    (extra keys are kept)."""

    model_config = ConfigDict(extra="allow", strict=True)

    number: Annotated[int, Field(ge=1), BeforeValidator(integral)]
    base: Annotated[int, Field(ge=1), BeforeValidator(integral)] | None
    time: str
    author: str
    edits: list[dict[str, Any]]
    skeleton: Annotated[Points, _rows_of_3("skeleton", "M")] = Field(
        description="(M, 3) ordered skeleton nodes, metres"
    )
    crossings: list[dict[str, Any]]
    particles: Annotated[Points, _rows_of_3("particles", "N")] = Field(
        description="(N, 3) particles, metres"
    )
    code_version: str


REVISION_TEMPLATES = {
    k: "malformed revision: {loc} = {input!r}"
    for k in ("number", "base", "time", "author", "edits", "skeleton", "crossings", "code_version")
}
REVISION_TEMPLATES["particles"] = "particles must be (N, 3), got {input!r}"
REVISION_TEMPLATES["skeleton"] = "skeleton must be (M, 3), got {input!r}"


class RevisionStore:
    """The revisions of one demo folder."""

    def __init__(self, demo_path: str | os.PathLike[str]) -> None:
        self.demo_path = Path(demo_path)
        self.dir = self.demo_path / "revisions"

    def _lock(self):
        return file_lock(self.dir / ".lock")

    def _remove_stale_temp_files(self) -> None:
        """Delete temp files a killed writer left (only called under the lock, so no writer
        is mid-way: every write into revisions/ happens inside `append`)."""
        if not self.dir.is_dir():
            return
        for name in os.listdir(self.dir):
            if name.startswith(".") and name.endswith(".tmp"):
                try:
                    os.unlink(self.dir / name)
                except OSError:
                    pass

    def numbers(self) -> list[int]:
        """Sorted revision numbers present on disk."""
        if not self.dir.is_dir():
            return []
        nums = []
        for name in os.listdir(self.dir):
            m = _REV_RE.match(name)
            if m:
                nums.append(int(m.group(1)))
        return sorted(nums)

    def path(self, number: int) -> Path:
        return self.dir / f"{int(number):06d}.json"

    def get(self, number: int) -> Revision:
        """Revision `number` (KeyError when absent)."""
        file = self.path(number)
        try:
            doc = json.loads(file.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise KeyError(f"{file}: no revision {number}") from None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DemoFormatError(file, f"invalid JSON: {exc}") from None
        if not isinstance(doc, dict):
            raise DemoFormatError(file, "a revision must be a JSON object")
        return Revision.from_dict(doc, file)

    def list(self) -> list[Revision]:
        """All revisions, oldest first."""
        return [self.get(n) for n in self.numbers()]

    def latest_number(self) -> int | None:
        nums = self.numbers()
        return nums[-1] if nums else None

    def latest(self) -> Revision | None:
        """The newest revision, or None when the demo was never corrected."""
        n = self.latest_number()
        return None if n is None else self.get(n)

    def append(
        self,
        base: int | None,
        author: str,
        edits: list[dict[str, Any]],
        skeleton: np.ndarray,
        crossings: list[dict[str, Any]],
        particles: np.ndarray,
        code_version: str | None = None,
        **extra: Any,
    ) -> Revision:
        """Save a new revision on top of `base` (None = on top of the raw perception).

        Raises StaleRevisionError when `base` is not the latest revision number.
        """
        particles = np.asarray(particles, dtype=np.float64)
        if particles.ndim != 2 or particles.shape[1] != 3 or not np.all(np.isfinite(particles)):
            raise ValueError(f"particles must be finite (N, 3), got {particles.shape}")
        skeleton = np.asarray(skeleton, dtype=np.float64).reshape(-1, 3)
        if not np.all(np.isfinite(skeleton)):
            raise ValueError("skeleton nodes contain NaN/inf")
        if not isinstance(edits, list) or not all(isinstance(e, dict) for e in edits):
            raise ValueError("edits must be a list of dicts")
        with self._lock():
            self._remove_stale_temp_files()
            latest = self.latest_number()
            if base != latest:
                raise StaleRevisionError(base, latest)
            number = 1 if latest is None else latest + 1
            rev = Revision(
                number=number,
                base=base,
                time=now(),
                author=str(author),
                edits=to_jsonable(edits),
                skeleton=skeleton,
                crossings=to_jsonable(list(crossings)),
                particles=particles,
                code_version=code_version or current_code_version(),
                extra=to_jsonable(extra),
            )
            atomic_write_json(self.path(number), rev.to_dict(), indent=None)
        return rev

    def restore(self, number: int, author: str, base: int | None = None) -> Revision:
        """Append a copy of revision `number` as the newest one (history stays intact)."""
        old = self.get(number)
        return self.append(
            base=self.latest_number() if base is None else base,
            author=author,
            edits=[{"op": "restore", "revision": number}],
            skeleton=old.skeleton,
            crossings=old.crossings,
            particles=old.particles,
        )
