"""A trained policy run as the app uses it: `load_run(path)`, `predict_chunk(run, demo, frame)`.

A run folder holds config.json, model.safetensors (best by validation loss), stats.json,
metrics.json (after `ropetwin eval`), curves.csv and curves.png.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from core.policy.checkpoint import load_weights
from core.policy.configuration_act import ACTConfig
from core.policy.modeling_act import ACTPolicy


class RunError(FileNotFoundError):
    """A run folder is missing or incomplete."""


def load_policy(run_dir: str | Path, device: str = "cpu") -> tuple[ACTPolicy, ACTConfig]:
    """The best checkpoint of a run, in eval mode on `device`."""
    run = Path(run_dir)
    for name in ("config.json", "model.safetensors"):
        if not (run / name).is_file():
            raise RunError(f"{run}: not a policy run (no {name})")
    cfg = ACTConfig.load(run / "config.json")
    policy = ACTPolicy(cfg)
    load_weights(run / "model.safetensors", policy, cfg)
    return policy.to(device).eval(), cfg


@dataclass
class PolicyRun:
    """A loaded run: its folder, config, policy and (if evaluated) metrics."""

    path: Path
    config: ACTConfig
    policy: ACTPolicy
    device: torch.device
    metrics: dict[str, Any] | None = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False)


def load_run(run_dir: str | Path, device: str = "cpu") -> PolicyRun:
    """Load a run folder for prediction."""
    policy, cfg = load_policy(run_dir, device)
    run = Path(run_dir)
    metrics = None
    if (run / "metrics.json").is_file():
        metrics = json.loads((run / "metrics.json").read_text())
    return PolicyRun(run, cfg, policy, torch.device(device), metrics)


def _demo_inputs(run: PolicyRun, demo) -> dict[str, np.ndarray]:
    """Per-demo arrays the policy reads, cached on the run (videos are decoded once)."""
    key = str(demo.path)
    if key in run._cache:
        return run._cache[key]
    from core.perception.derived import initial_particles
    from core.policy.dataset import resample_particles, resize_depth, resize_frames
    from core.sim.derived import read_playback_particles

    cfg = run.config
    arrays: dict[str, Any] = {"poses": np.asarray(demo.poses(), dtype=np.float32)}
    if cfg.variant == "particles":
        raw = read_playback_particles(demo)
        if raw is not None:
            parts = np.asarray(raw, dtype=np.float32)
        else:  # no playback yet: only the initial state is known
            parts = np.asarray(initial_particles(demo), dtype=np.float32)[None]
        if parts.shape[1] != cfg.n_particles:
            parts = resample_particles(parts, cfg.n_particles)
        arrays["particles"] = parts
    else:
        arrays["frames"] = {
            c: resize_frames(
                np.asarray(demo.wrist_frames(c), np.uint8), cfg.image_height, cfg.image_width
            )
            for c in cfg.cameras
        }
    if cfg.uses_depth:
        arrays["depth"] = {
            c: resize_depth(demo.wrist_depth(c), cfg.image_height, cfg.image_width)
            for c in cfg.cameras
        }
    run._cache.clear()  # keep one demo
    run._cache[key] = arrays
    return arrays


@torch.no_grad()
def predict_chunk(run: PolicyRun, demo, frame: int) -> np.ndarray:
    """The (k, 16) action chunk the policy predicts at `frame` of a core.data Demo."""
    return predict_chunks(run, demo, [frame], batch_size=1)[0]


def predict_chunks(run: PolicyRun, demo, frames: Sequence[int], batch_size: int = 16) -> np.ndarray:
    """(len(frames), k, 16) chunks at several frames of a Demo, `batch_size` frames per
    forward pass (the same model as `predict_chunk`, many times faster for a whole demo)."""
    arrays = _demo_inputs(run, demo)
    n = arrays["poses"].shape[0]
    idx = np.asarray(list(frames), dtype=int)
    if len(idx) and (idx.min() < 0 or idx.max() >= n):
        raise IndexError(f"{demo.path}: frames outside 0..{n - 1}")
    if run.config.variant == "particles" and len(idx) and idx.max() >= arrays["particles"].shape[0]:
        raise ValueError(f"{demo.path}: no playback particles for frame {idx.max()}; process it")
    dev = run.device
    out = []
    with torch.no_grad():
        for b in range(0, len(idx), max(1, batch_size)):
            sel = idx[b : b + batch_size]
            inp = {"proprio": torch.as_tensor(arrays["poses"][sel], device=dev)}
            if run.config.variant == "particles":
                inp["particles"] = torch.as_tensor(arrays["particles"][sel], device=dev)
            else:
                cams = [arrays["frames"][c][sel] for c in run.config.cameras]
                inp["images"] = torch.as_tensor(np.stack(cams, axis=1), device=dev)
            if run.config.uses_depth:
                d = np.stack([arrays["depth"][c][sel] for c in run.config.cameras], axis=1)
                inp["depth"] = torch.as_tensor(d.astype(np.float32), device=dev)
            out.append(run.policy.predict(**inp).float().cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, run.config.chunk_size, 16), np.float32)


def predict_from_arrays(
    run: PolicyRun,
    proprio: np.ndarray,
    particles: np.ndarray | None = None,
    images: np.ndarray | None = None,
    depth: np.ndarray | None = None,
) -> np.ndarray:
    """(k, 16) chunk from raw arrays: proprio (16,), particles (N,3) or images (V,H,W,3)
    (+ depth (V,H,W) mm for rgbd)."""
    dev = run.device
    inp: dict[str, torch.Tensor] = {
        "proprio": torch.as_tensor(np.asarray(proprio, np.float32)[None], device=dev)
    }
    if particles is not None:
        inp["particles"] = torch.as_tensor(np.asarray(particles, np.float32)[None], device=dev)
    if images is not None:
        inp["images"] = torch.as_tensor(np.asarray(images, np.uint8)[None], device=dev)
    if depth is not None:
        inp["depth"] = torch.as_tensor(np.asarray(depth, np.float32)[None], device=dev)
    with torch.no_grad():
        return run.policy.predict(**inp)[0].float().cpu().numpy()
