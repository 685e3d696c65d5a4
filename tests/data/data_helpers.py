"""Builders of small datasets with the real writer API (tiny images, few frames)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.data.snapshot import CameraInfo, write_snapshot
from core.data.store import Dataset

ROPE = {"length": 1.0, "radius": 0.005, "name": "rope_a"}
H, W = 24, 32


def make_cameras(n: int = 2) -> list[CameraInfo]:
    K = np.array([[40.0, 0.0, W / 2], [0.0, 40.0, H / 2], [0.0, 0.0, 1.0]])
    cams = []
    for i in range(n):
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down
        T[:3, 3] = [0.1 * i, 0.0, 0.6]
        cams.append(CameraInfo(f"cam{i}", W, H, K, T, 1000.0))
    return cams


def snapshot_arrays(cams: list[CameraInfo], seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    rgb = {c.name: rng.integers(0, 255, (c.height, c.width, 3), dtype=np.uint8) for c in cams}
    depth = {c.name: rng.uniform(0.4, 0.7, (c.height, c.width)) for c in cams}
    for d in depth.values():
        d[0, 0] = 0.0  # one missing measurement
    mask = {c.name: rng.random((c.height, c.width)) > 0.5 for c in cams}
    return {"cameras": cams, "rgb": rgb, "depth_m": depth, "mask": mask}


def write_snapshot_dir(path: Path, n_cams: int = 2, seed: int = 0) -> Path:
    a = snapshot_arrays(make_cameras(n_cams), seed)
    write_snapshot(path, a["cameras"], a["rgb"], a["depth_m"], a["mask"])
    return path


def make_poses(T: int, seed: int = 0) -> np.ndarray:
    """A smooth bimanual trajectory (T,16) with unit quaternions."""
    from scipy.spatial.transform import Rotation

    s = np.linspace(0.0, 1.0, T)
    poses = np.zeros((T, 16))
    for arm, sign in ((0, -1.0), (1, 1.0)):
        b = arm * 8
        poses[:, b + 0] = sign * 0.2 + 0.05 * s
        poses[:, b + 1] = 0.1 * np.sin(2 * s + seed)
        poses[:, b + 2] = 0.05 + 0.02 * s
        poses[:, b + 3 : b + 7] = Rotation.from_euler("z", (0.5 * s + arm)[:, None]).as_quat()
        poses[:, b + 7] = 1.0 - 0.5 * s
    return poses


def smooth_frames(T: int, h: int = H, w: int = W, seed: int = 0) -> np.ndarray:
    """Gradient frames that survive lossy MP4 coding (so round-trips can be compared)."""
    yy, xx = np.mgrid[0:h, 0:w]
    frames = np.empty((T, h, w, 3), dtype=np.uint8)
    for t in range(T):
        frames[t, :, :, 0] = (xx * 255 // max(w - 1, 1) + 8 * t + seed) % 256
        frames[t, :, :, 1] = yy * 255 // max(h - 1, 1)
        frames[t, :, :, 2] = 128
    return frames


def build_dataset(
    root: Path,
    demos: list[tuple[str, str]] = (("d0", "train"), ("d1", "val"), ("d2", "test")),
    T: int = 8,
    n_particles: int = 10,
    wrist: bool = True,
    playback: bool = True,
) -> Dataset:
    """A dataset of small demos; optionally with derived/playback.npz (revision None)."""
    ds = Dataset.create(root, "tiny", {"rope_a": ROPE})
    for i, (demo_id, split) in enumerate(demos):
        frames = {"left": smooth_frames(T, seed=i), "right": smooth_frames(T, seed=50 + i)}
        demo = ds.add_demo(
            demo_id,
            "rope_a",
            split,
            "synthetic",
            make_poses(T, seed=i),
            snapshot=snapshot_arrays(make_cameras(1), seed=i),
            wrist=frames if wrist else None,
            ground_truth={"centerline": np.zeros((5, 3)), "crossings": []},
        )
        if playback:
            write_playback(demo, T, n_particles, offset=float(i), revision=None)
    return ds


def write_playback(demo, T: int, n: int, offset: float = 0.0, revision: int | None = None):
    particles = (np.arange(T * n * 3, dtype=np.float32).reshape(T, n, 3) * 1e-3) + offset
    demo.derived_dir.mkdir(parents=True, exist_ok=True)
    np.savez(demo.derived_dir / "playback.npz", particles=particles)
    demo.record_provenance("playback", params={"settle_seconds": 0.5}, revision=revision)
    return particles


def write_perception(demo, particles: np.ndarray) -> None:
    """A derived perception result whose particles (and skeleton) are `particles`."""
    from core.perception.derived import write_perception as write
    from core.perception.result import Diagnostics, PerceptionResult, PointCloud
    from core.perception.skeleton import Skeleton

    particles = np.asarray(particles, dtype=np.float64)
    empty = PointCloud(np.zeros((0, 3)), np.zeros((0, 3)))
    write(demo, PerceptionResult(particles, [], Skeleton(particles), empty, Diagnostics()))
