"""Physical parameters of one rope type and the four dataset presets ("rope_d" is the stiffest).

Units: metres, kilograms, seconds. `bend_stiffness` and `twist_stiffness` are the continuum
rigidities EI and GJ [N m^2]; the simulator divides them by the segment length to get the
per-joint angular spring constants [N m / rad].

It is part of the dataset format (dataset.json stores `ropes: {id: RopeParams.to_dict()}`), so it
lives in core.data; core.sim builds its model from it.
"""

from __future__ import annotations

from dataclasses import asdict, field
from typing import Annotated, Any

from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass

from core.data.validation import reports_as

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False, strict=True)]
Unit = Annotated[float, Field(strict=True, ge=0, le=1)]

_NUMBER = {
    "type": "RopeParams.{key} must be a number, got {input!r}",
    "finite_number": "RopeParams.{key} must be finite, got {input!r}",
    "greater_than": "RopeParams.{key} must be > 0, got {input!r}",
    "greater_than_equal": "RopeParams.{key} must be >= 0, got {input!r}",
}
_NUMBERS = ("length", "radius", "mass_per_m", "bend_stiffness", "twist_stiffness", "damping")
TEMPLATES = {
    **{k: _NUMBER for k in (*_NUMBERS, "friction")},
    "n_particles": "RopeParams.n_particles must be an int >= 3, got {input!r}",
    "colour": "RopeParams.colour must be 3 floats in [0, 1], got {input!r}",
    "name": "RopeParams.name must be a string, got {input!r}",
}


@reports_as(ValueError, TEMPLATES)
@dataclass(frozen=True, config=ConfigDict(extra="forbid"))  # each field strict: no "1" for 1
class RopeParams:
    """One rope type: geometry, mass, stiffness, damping and table friction (a pydantic
    dataclass: fields are validated on construction, ValueError names the field)."""

    length: Positive = 0.8
    radius: Positive = 0.005
    mass_per_m: Positive = 0.05
    bend_stiffness: NonNegative = 2.0e-4
    twist_stiffness: NonNegative = 2.0e-4
    damping: NonNegative = 0.02
    friction: NonNegative = 0.6
    n_particles: Annotated[int, Field(ge=3, strict=True)] = 100
    name: Annotated[str, Field(strict=True)] = ""
    colour: tuple[Unit, Unit, Unit] = field(  # a list too
        default=(0.85, 0.2, 0.15)
    )

    def __post_init__(self) -> None:
        if self.radius * 4.0 > self.length:
            raise ValueError(
                f"RopeParams.radius ({self.radius}) is too large for length {self.length}"
            )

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
        return cls(**d)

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
