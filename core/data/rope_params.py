"""Physical parameters of one rope type and the four dataset presets ("rope_d" is the stiffest).

Units: metres, kilograms, seconds. `bend_stiffness` and `twist_stiffness` are the continuum
rigidities EI and GJ [N m^2]; the simulator divides them by the segment length to get the
per-joint angular spring constants [N m / rad].

It is part of the dataset format (dataset.json stores `ropes: {id: RopeParams.to_dict()}`), so it
lives in core.data; core.sim builds its model from it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass(frozen=True)
class RopeParams:
    """One rope type: geometry, mass, stiffness, damping and table friction."""

    length: float = 0.8
    radius: float = 0.005
    mass_per_m: float = 0.05
    bend_stiffness: float = 2.0e-4
    twist_stiffness: float = 2.0e-4
    damping: float = 0.02
    friction: float = 0.6
    n_particles: int = 100
    name: str = ""
    colour: tuple[float, float, float] = field(default=(0.85, 0.2, 0.15))

    def __post_init__(self) -> None:
        positive = ("length", "radius", "mass_per_m")
        non_negative = ("bend_stiffness", "twist_stiffness", "damping", "friction")
        for key in positive + non_negative:
            value = getattr(self, key)
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise ValueError(f"RopeParams.{key} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"RopeParams.{key} must be finite, got {value!r}")
            if key in positive and value <= 0:
                raise ValueError(f"RopeParams.{key} must be > 0, got {value!r}")
            if value < 0:
                raise ValueError(f"RopeParams.{key} must be >= 0, got {value!r}")
        if not isinstance(self.n_particles, int) or self.n_particles < 3:
            raise ValueError(
                f"RopeParams.n_particles must be an int >= 3, got {self.n_particles!r}"
            )
        if self.radius * 4.0 > self.length:
            raise ValueError(
                f"RopeParams.radius ({self.radius}) is too large for length {self.length}"
            )
        colour = tuple(float(c) for c in self.colour)
        if len(colour) != 3 or not all(0.0 <= c <= 1.0 for c in colour):
            raise ValueError(f"RopeParams.colour must be 3 floats in [0, 1], got {self.colour!r}")
        object.__setattr__(self, "colour", colour)

    @property
    def segment_length(self) -> float:
        """Rest length of one of the n_particles - 1 segments [m]."""
        return self.length / (self.n_particles - 1)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dict (colour as a list)."""
        d = asdict(self)
        d["colour"] = list(self.colour)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RopeParams:
        """Inverse of `to_dict`; unknown keys are a clear error, missing keys take defaults."""
        if not isinstance(d, dict):
            raise ValueError(f"RopeParams.from_dict needs a dict, got {type(d).__name__}")
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"RopeParams.from_dict: unknown keys {unknown}")
        kwargs = dict(d)
        if "colour" in kwargs:
            kwargs["colour"] = tuple(kwargs["colour"])
        return cls(**kwargs)

    def with_(self, **changes: Any) -> RopeParams:
        """A copy with some fields changed (validated again)."""
        d = asdict(self)
        d.update(changes)
        return RopeParams(**d)


# Four rope types of the dataset; lengths, radii, colours and stiffness differ.
# "rope_d" is the held-out test rope and clearly the stiffest (about 10x rope_a's bending).
ROPE_PRESETS: dict[str, RopeParams] = {
    "rope_a": RopeParams(
        length=0.80,
        radius=0.005,
        mass_per_m=0.045,
        bend_stiffness=1.0e-4,
        twist_stiffness=1.0e-4,
        damping=0.02,
        friction=0.6,
        name="rope_a",
        colour=(0.85, 0.20, 0.15),
    ),
    "rope_b": RopeParams(
        length=0.90,
        radius=0.006,
        mass_per_m=0.060,
        bend_stiffness=2.0e-4,
        twist_stiffness=2.0e-4,
        damping=0.02,
        friction=0.6,
        name="rope_b",
        colour=(0.15, 0.45, 0.85),
    ),
    "rope_c": RopeParams(
        length=0.70,
        radius=0.004,
        mass_per_m=0.035,
        bend_stiffness=1.5e-4,
        twist_stiffness=1.5e-4,
        damping=0.02,
        friction=0.5,
        name="rope_c",
        colour=(0.95, 0.75, 0.10),
    ),
    "rope_d": RopeParams(
        length=1.00,
        radius=0.0055,
        mass_per_m=0.055,
        bend_stiffness=1.2e-3,
        twist_stiffness=1.0e-3,
        damping=0.03,
        friction=0.6,
        name="rope_d",
        colour=(0.20, 0.70, 0.30),
    ),
}
