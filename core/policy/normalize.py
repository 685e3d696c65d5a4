"""Z-score statistics of the training set, stored inside the checkpoint as model buffers.

Proprio, actions and particles are normalised with their training-split mean and standard
deviation (std floored at `min_std`, as ACT does); images use the ImageNet mean/std; wrist depth
(millimetres in, as stored) is clipped to [0, depth_max_m] metres and z-scored with the training
split's mean/std over all its pixels (0 = no measurement counts as 0 m).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

STAT_KEYS = ("proprio", "action", "particles", "depth")
MM_PER_M = 1000.0


def depth_metres(depth_mm: np.ndarray, depth_max_m: float) -> np.ndarray:
    """Stored depth (mm) -> metres clipped to [0, depth_max_m] (what the rgbd policy sees)."""
    return np.clip(np.asarray(depth_mm, dtype=np.float64) / MM_PER_M, 0.0, depth_max_m)


def compute_stats(
    proprio: np.ndarray,
    actions: np.ndarray,
    particles: np.ndarray | None,
    min_std: float,
    depth_m: np.ndarray | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """Mean/std per channel: proprio (…,16), actions (…,16), particles (…,3) over all points,
    depth (metres, clipped) one value over all pixels."""
    out: dict[str, dict[str, np.ndarray]] = {}
    arrays = {"proprio": proprio, "action": actions}
    if particles is not None:
        arrays["particles"] = particles
    if depth_m is not None:
        arrays["depth"] = np.asarray(depth_m).reshape(-1, 1)
    for key, arr in arrays.items():
        flat = np.asarray(arr, dtype=np.float64).reshape(-1, arr.shape[-1])
        if flat.shape[0] == 0:
            raise ValueError(f"cannot compute {key} statistics from an empty array")
        mean = flat.mean(axis=0)
        std = np.maximum(flat.std(axis=0), min_std)
        out[key] = {"mean": mean.astype(np.float32), "std": std.astype(np.float32)}
    return out


class Normalizer(nn.Module):
    """Holds mean/std buffers (saved with the weights) and applies z-scoring on the device."""

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        with_particles: bool,
        with_depth: bool = False,
        depth_max_m: float = 2.0,
    ) -> None:
        super().__init__()
        self.with_particles = with_particles
        self.with_depth = with_depth
        self.depth_max_m = float(depth_max_m)
        self.register_buffer("proprio_mean", torch.zeros(state_dim))
        self.register_buffer("proprio_std", torch.ones(state_dim))
        self.register_buffer("action_mean", torch.zeros(action_dim))
        self.register_buffer("action_std", torch.ones(action_dim))
        if with_particles:
            self.register_buffer("particles_mean", torch.zeros(3))
            self.register_buffer("particles_std", torch.ones(3))
        if with_depth:
            self.register_buffer("depth_mean", torch.zeros(1))
            self.register_buffer("depth_std", torch.ones(1))
        self.register_buffer("image_mean", torch.tensor(IMAGENET_MEAN).view(1, 1, 3, 1, 1))
        self.register_buffer("image_std", torch.tensor(IMAGENET_STD).view(1, 1, 3, 1, 1))

    def _keys(self) -> list[str]:
        return (
            ["proprio", "action"]
            + (["particles"] if self.with_particles else [])
            + (["depth"] if self.with_depth else [])
        )

    def set_stats(self, stats: dict[str, dict[str, Any]]) -> None:
        """Copy statistics (arrays or lists) into the buffers."""
        for key in self._keys():
            if key not in stats:
                raise ValueError(f"statistics lack {key!r}")
            for part in ("mean", "std"):
                buf = getattr(self, f"{key}_{part}")
                value = torch.as_tensor(np.asarray(stats[key][part]), dtype=buf.dtype)
                if value.shape != buf.shape:
                    raise ValueError(
                        f"{key} {part} has shape {tuple(value.shape)}, expected {tuple(buf.shape)}"
                    )
                buf.copy_(value)

    def stats_dict(self) -> dict[str, dict[str, list[float]]]:
        return {
            k: {p: getattr(self, f"{k}_{p}").float().cpu().tolist() for p in ("mean", "std")}
            for k in self._keys()
        }

    def proprio(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.proprio_mean) / self.proprio_std

    def action(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.action_mean) / self.action_std

    def unaction(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.action_std + self.action_mean

    def particles(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.particles_mean) / self.particles_std

    def images(self, x: torch.Tensor) -> torch.Tensor:
        """(B, V, 3, H, W) in [0, 1] (or uint8 0..255) -> ImageNet-normalised floats."""
        if x.dtype == torch.uint8:
            x = x.to(self.image_mean.dtype) / 255.0
        return (x - self.image_mean) / self.image_std

    def depth(self, x: torch.Tensor) -> torch.Tensor:
        """(B, V, H, W) depth in millimetres (any dtype) -> (B, V, 1, H, W) z-scored metres."""
        m = (x.to(self.depth_mean.dtype) / MM_PER_M).clamp(0.0, self.depth_max_m)
        return ((m - self.depth_mean) / self.depth_std).unsqueeze(2)
