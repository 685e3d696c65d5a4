"""Small in-memory demos for the policy tests (no simulation: smooth made-up trajectories)."""

from __future__ import annotations

import numpy as np

from core.policy.dataset import DemoArrays


def make_demo(
    demo_id: str, split: str, n_frames: int, seed: int, cams=(), depth: bool = False
) -> DemoArrays:
    """Two grippers moving on smooth curves; a rope whose particles follow the left gripper.
    Wrist frames show a bright band at the left gripper's x; with `depth` the same band is a
    near surface (150 mm) on a 400 mm background, in uint16 millimetres."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n_frames)[:, None]
    phase = rng.uniform(0, 2 * np.pi)
    poses = np.zeros((n_frames, 16), np.float32)
    for arm, off in ((0, -0.2), (1, 0.2)):
        base = arm * 8
        poses[:, base + 0] = off + 0.1 * np.sin(2 * np.pi * t[:, 0] + phase)
        poses[:, base + 1] = 0.1 * np.cos(2 * np.pi * t[:, 0] + phase)
        poses[:, base + 2] = 0.05 + 0.05 * t[:, 0]
        poses[:, base + 6] = 1.0  # identity quaternion (xyzw)
        poses[:, base + 7] = (t[:, 0] > 0.5).astype(np.float32)
    s = np.linspace(0, 1, 100)[None, :, None]
    particles = np.concatenate(
        [
            poses[:, None, 0:1] + 0.4 * s,
            poses[:, None, 1:2] + 0.02 * np.sin(6 * s + phase),
            np.full((n_frames, 100, 1), 0.0025),
        ],
        axis=2,
    ).astype(np.float32)
    frames = {}
    for c in cams:
        img = np.zeros((n_frames, 64, 64, 3), np.uint8)
        x = ((poses[:, 0] + 0.4) / 0.8 * 63).astype(int).clip(0, 63)
        for i in range(n_frames):
            img[i, :, max(0, x[i] - 3) : x[i] + 3] = 255
        frames[c] = img
    depths = {}
    for c in cams if depth else ():
        d = np.full((n_frames, 64, 64), 400, np.uint16)
        x = ((poses[:, 8] + 0.4) / 0.8 * 63).astype(int).clip(0, 63)  # the right gripper's x
        for i in range(n_frames):
            d[i, :, max(0, x[i] - 3) : x[i] + 3] = 150
        depths[c] = d
    return DemoArrays(demo_id, split, "rope_a", poses, particles, frames, depth=depths)
