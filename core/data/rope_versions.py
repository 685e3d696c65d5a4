"""Versions of a rope's physical parameters: the catalogue values (version 0) and each fit after.

Version 0 is the rope's entry in dataset.json `ropes` (the nominal parameters, never replaced
by a fit). Later versions are append-only files `ropes/<rope_id>/<NNNNNN>.json`, written
atomically under `ropes/<rope_id>/.lock`; dataset.json `rope_versions: {rope_id: n}` names the
current one (absent = 0). A new version is written first and made current second, so a crash
in between leaves the previous version current and the new file merely unused.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.data.atomic import atomic_write_json
from core.data.errors import DemoFormatError
from core.data.files import read_json
from core.data.jsonable import to_jsonable
from core.data.locking import file_lock
from core.data.provenance import code_version, now
from core.data.rope_params import RopeParams

ROPES_DIR = "ropes"
FORMAT = "ropetwin-rope-version"
NOMINAL = 0
_FILE = re.compile(r"^(\d{6})\.json$")

# Physical range of each fitted parameter (SI units, see RopeParams). A value outside is not a
# rope a lab handles (or a fit that ran away): adding it as a version is refused.
PHYSICAL_RANGE: dict[str, tuple[float, float]] = {
    "bend_stiffness": (1e-6, 1e-1),  # EI [N m^2]: sewing thread .. a stiff hose
    "twist_stiffness": (1e-6, 1e-1),  # GJ [N m^2]
    "damping": (1e-4, 1.0),  # [s] joint damping per unit stiffness
    "friction": (0.05, 2.0),  # Coulomb coefficient on the table
    "mass_per_m": (1e-3, 1.0),  # [kg/m]
}


class RopeVersionError(ValueError):
    """A rope version that cannot be read, added or picked (the message names what)."""


@dataclass(frozen=True)
class RopeVersion:
    """One version of a rope's parameters and where it came from."""

    number: int
    params: RopeParams
    time: str = ""
    source: str = "nominal"  # "nominal" | "fit-rope" | "manual" | ...
    base: int | None = None  # the version that was current when this one was made
    info: dict[str, Any] | None = None  # e.g. the fit's summary and report file

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "number": self.number,
            "base": self.base,
            "time": self.time,
            "source": self.source,
            "params": self.params.to_dict(),
            "info": to_jsonable(self.info or {}),
            "code_version": code_version(),
        }


def check_physical(params: RopeParams, where: str = "RopeParams") -> None:
    """RopeVersionError naming each fitted parameter outside PHYSICAL_RANGE."""
    bad = []
    for key, (lo, hi) in PHYSICAL_RANGE.items():
        v = float(getattr(params, key))
        if not (math.isfinite(v) and lo <= v <= hi):
            bad.append(f"{key} = {v:g} outside [{lo:g}, {hi:g}]")
    if bad:
        raise RopeVersionError(f"{where}: parameter outside physical range: " + "; ".join(bad))


def rope_dir(root: Path, rope_id: str) -> Path:
    return Path(root) / ROPES_DIR / rope_id


def version_path(root: Path, rope_id: str, number: int) -> Path:
    return rope_dir(root, rope_id) / f"{number:06d}.json"


def version_numbers(root: Path, rope_id: str) -> list[int]:
    """The numbers of the stored versions after the nominal one, ascending."""
    folder = rope_dir(root, rope_id)
    if not folder.is_dir():
        return []
    return sorted(int(m.group(1)) for p in folder.iterdir() if (m := _FILE.match(p.name)))


def read_version(root: Path, rope_id: str, number: int) -> RopeVersion:
    """Version `number` (> 0) of a rope from its file; DemoFormatError naming a broken file."""
    file = version_path(root, rope_id, number)
    if not file.exists():
        raise RopeVersionError(f"{file}: rope {rope_id!r} has no version {number}")
    doc = read_json(file)
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("number") != number:
        raise DemoFormatError(file, f"not a {FORMAT} file for version {number}")
    try:
        params = RopeParams.from_dict(doc["params"])
    except (KeyError, ValueError) as exc:
        raise DemoFormatError(file, f"params: {exc}") from None
    return RopeVersion(
        number,
        params,
        doc.get("time", ""),
        doc.get("source", ""),
        doc.get("base"),
        doc.get("info") or {},
    )


def append_version(
    root: Path,
    rope_id: str,
    params: RopeParams,
    base: int,
    source: str,
    info: dict[str, Any] | None = None,
) -> RopeVersion:
    """Write the next version file of `rope_id` (never replacing one); returns it."""
    check_physical(params, f"rope {rope_id!r}")
    folder = rope_dir(root, rope_id)
    folder.mkdir(parents=True, exist_ok=True)
    with file_lock(folder / ".lock"):
        number = max(version_numbers(root, rope_id), default=NOMINAL) + 1
        ver = RopeVersion(number, params, now(), source, base, info)
        atomic_write_json(version_path(root, rope_id, number), ver.to_dict())
    return ver
