"""`ACTConfig`: every hyper-parameter of an ACT policy (model, loss, optimiser), saved as JSON.

The defaults are the ones of issue 5 (ACT as published: d=512, 8 heads, 4 encoder and 7 decoder
layers, chunk k=20, KL weight 10, AdamW 1e-5). A run's `config.json` is this dataclass.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass

from core.data.conventions import DEFAULT_CHUNK_SIZE
from core.data.validation import reports_as

VARIANTS = ("particles", "vision", "rgbd")
IMAGE_VARIANTS = ("vision", "rgbd")  # the wrist-camera variants (RGB; RGB + depth)
PositiveInt = Annotated[int, Field(gt=0)]
Rate = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class ConfigError(ValueError):
    """A config file or value is invalid (names the file or field)."""


_POSITIVE = "{key} must be a positive integer, got {input!r}"
TEMPLATES = {
    "variant": f"variant must be one of {VARIANTS}, got {{input!r}}",
    "backbone": "backbone must be 'resnet18', got {input!r}",
    "dropout": "dropout must be in [0, 1), got {input!r}",
    "cameras": "cameras must be a list of camera names, got {input!r}",
    **{
        k: _POSITIVE
        for k in (
            "state_dim",
            "action_dim",
            "chunk_size",
            "n_particles",
            "image_height",
            "image_width",
            "dim_model",
            "n_heads",
            "dim_feedforward",
            "n_encoder_layers",
            "n_decoder_layers",
            "n_vae_encoder_layers",
            "latent_dim",
            "particle_hidden_dim",
        )
    },
    **{
        k: "{key} must be a non-negative number, got {input!r}"
        for k in ("kl_weight", "lr", "lr_backbone", "weight_decay", "grad_clip_norm", "min_std")
    },
    "depth_max_m": "depth_max_m must be a positive number, got {input!r}",
}


@reports_as(ConfigError, TEMPLATES)
@dataclass(config=ConfigDict(strict=True, extra="forbid"))
class ACTConfig:
    """ACT hyper-parameters; `variant` selects the observation encoder: particles, wrist RGB
    ("vision") or wrist RGB + depth ("rgbd", a 4-channel ResNet-18 stem).
    A pydantic dataclass: fields are validated on construction (ConfigError names the field)."""

    variant: Literal["particles", "vision", "rgbd"] = "particles"
    # Arrays
    state_dim: PositiveInt = 16  # proprio: bimanual [x, y, z, qx, qy, qz, qw, open] x 2
    action_dim: PositiveInt = 16
    chunk_size: PositiveInt = DEFAULT_CHUNK_SIZE  # k
    n_particles: PositiveInt = 100
    # Vision
    cameras: Annotated[tuple[str, ...], Field(strict=False)] = ("left", "right")  # or a list
    image_height: PositiveInt = 480
    image_width: PositiveInt = 640
    backbone: Literal["resnet18"] = "resnet18"
    frozen_backbone_bn: bool = False  # True when ImageNet weights are loaded (as DETR/ACT)
    # Depth (rgbd): metres clipped to [0, depth_max_m], then z-scored with training statistics
    depth_max_m: Annotated[float, Field(gt=0, allow_inf_nan=False)] = 2.0
    # Transformer
    dim_model: PositiveInt = 512
    n_heads: PositiveInt = 8
    dim_feedforward: PositiveInt = 3200
    n_encoder_layers: PositiveInt = 4
    n_decoder_layers: PositiveInt = 7
    n_vae_encoder_layers: PositiveInt = 4
    dropout: Annotated[float, Field(ge=0, lt=1)] = 0.1
    latent_dim: PositiveInt = 32
    particle_hidden_dim: PositiveInt = 512  # width of the particle MLP's hidden layer
    # Loss
    kl_weight: Rate = 10.0
    # Optimiser
    lr: Rate = 1e-5
    lr_backbone: Rate = 1e-5
    weight_decay: Rate = 1e-4
    grad_clip_norm: Rate = 10.0
    # Normalisation floor for standard deviations (as ACT: std clipped at 1e-2)
    min_std: Rate = 1e-2
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ConfigError naming the first invalid combination of fields (each field's own
        type and range are checked by the model on construction)."""
        if self.dim_model % self.n_heads:
            raise ConfigError(
                f"dim_model ({self.dim_model}) must divide by n_heads ({self.n_heads})"
            )
        if self.dim_model % 2:
            raise ConfigError("dim_model must be even (sinusoidal position encodings)")
        if self.uses_images and self.dim_model % 4:
            raise ConfigError("dim_model must divide by 4 for 2D sinusoidal encodings")
        if self.uses_images and not self.cameras:
            raise ConfigError(f"the {self.variant} variant needs at least one camera")

    @property
    def uses_images(self) -> bool:
        """True for the wrist-camera variants (vision, rgbd)."""
        return self.variant in IMAGE_VARIANTS

    @property
    def uses_depth(self) -> bool:
        """True for the RGB-D variant (wrist depth beside RGB)."""
        return self.variant == "rgbd"

    @classmethod
    def tiny(cls, variant: str = "particles", **overrides: Any) -> ACTConfig:
        """A very small config for tests and CPU smoke runs (d=32, one layer each)."""
        base: dict[str, Any] = dict(
            variant=variant,
            dim_model=32,
            n_heads=4,
            dim_feedforward=64,
            n_encoder_layers=1,
            n_decoder_layers=1,
            n_vae_encoder_layers=1,
            latent_dim=8,
            particle_hidden_dim=32,
            image_height=64,
            image_width=64,
            lr=1e-3,
            lr_backbone=1e-3,
        )
        base.update(overrides)
        return cls(**base)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["cameras"] = list(self.cameras)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "<dict>") -> ACTConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"{source}: unknown ACTConfig field(s) {unknown}")
        try:
            return cls(**d)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None
        except TypeError as exc:
            raise ConfigError(f"{source}: {exc}") from None

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str, source: str = "<json>") -> ACTConfig:
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{source}: not valid JSON ({exc})") from None
        if not isinstance(d, dict):
            raise ConfigError(f"{source}: expected a JSON object")
        return cls.from_dict(d, source=source)

    def save(self, path: str | Path) -> None:
        from core.data.atomic import atomic_write_text

        atomic_write_text(path, self.to_json() + "\n")

    @classmethod
    def load(cls, path: str | Path) -> ACTConfig:
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"{p}: config file not found")
        return cls.from_json(p.read_text(encoding="utf-8"), source=str(p))

    def model_fields(self) -> dict[str, Any]:
        """The fields that fix the model's parameters (optimiser/loss fields excluded)."""
        skip = {"lr", "lr_backbone", "weight_decay", "grad_clip_norm", "kl_weight", "extra"}
        return {k: v for k, v in self.to_dict().items() if k not in skip}

    def diff(self, other: ACTConfig) -> dict[str, tuple[Any, Any]]:
        """Model fields that differ between two configs: {name: (self, other)}."""
        a, b = self.model_fields(), other.model_fields()
        return {k: (a[k], b.get(k)) for k in a if a[k] != b.get(k)}
