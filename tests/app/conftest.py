"""A tiny dataset for the app tests, built with the real writers (core.data, core.sim playback).

Two demos of a rope laid in one loop (one crossing, known over/under), 30 frames of a left
gripper grasping the free end and pulling it; perception results are written from the
constructed geometry so the tests do not depend on perception's accuracy.
"""

from __future__ import annotations

import contextlib
import shutil
import socket
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

N_FRAMES = 30


def loop_rope(length: float, radius: float, over_branch: int = 1, n: int = 60) -> tuple:
    """Nodes (n, 3) of a prolate-cycloid loop with one crossing; (s_over, s_under, position)."""
    r, d = 0.06, 0.12
    u = np.linspace(-np.pi - 1.2, np.pi + 1.2, 4000)
    xy = np.stack([r * u - d * np.sin(u), d * np.cos(u)], axis=1)
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    xy = xy * (length * 0.97 / cum[-1])
    cum = cum * (length * 0.97 / cum[-1])
    # Crossing at u = +-u0 with r*u0 = d*sin(u0).
    u0 = 1.8954942670339809
    s_a = np.interp(-u0, u, cum) / cum[-1]
    s_b = np.interp(u0, u, cum) / cum[-1]
    s_over, s_under = (s_b, s_a) if over_branch == 1 else (s_a, s_b)
    frac = cum / cum[-1]
    z = np.full(len(u), radius)
    bump = np.clip(1.0 - np.abs(frac - s_over) * cum[-1] / 0.04, 0.0, 1.0)
    z += 2.0 * radius * bump * bump * (3 - 2 * bump)
    pts = np.concatenate([xy, z[:, None]], axis=1)
    pts[:, 1] -= pts[:, 1].mean()
    targets = np.linspace(0, cum[-1], n)
    nodes = np.stack([np.interp(targets, cum, pts[:, k]) for k in range(3)], axis=1)
    pos = np.array([np.interp(s_over * cum[-1], cum, pts[:, k]) for k in range(3)])
    return nodes, float(s_over), float(s_under), pos


def pull_poses(start: np.ndarray, n_frames: int = N_FRAMES) -> np.ndarray:
    """Left gripper closes on the rope end and pulls it 12 cm; the right one stays parked."""
    poses = np.zeros((n_frames, 16))
    down = np.array([1.0, 0.0, 0.0, 0.0])  # xyzw: approach (+z of the gripper) points down
    for t in range(n_frames):
        p = start.copy()
        if t >= 10:
            f = (t - 10) / max(n_frames - 11, 1)
            p = p + np.array([-0.12 * f, 0.0, 0.03 * f])
        openness = 1.0 if t < 6 else 0.0
        poses[t, :3], poses[t, 3:7], poses[t, 7] = p, down, openness
        poses[t, 8:11], poses[t, 11:15], poses[t, 15] = (0.3, 0.35, 0.3), down, 1.0
    return poses


def wrist_frames(n_frames: int, h: int, w: int, cam: int) -> np.ndarray:
    """(T, h, w, 3) uint8: a bright square sliding across a dark view (what a vision policy
    needs to run; nothing to learn from)."""
    frames = np.full((n_frames, h, w, 3), 30, np.uint8)
    for t in range(n_frames):
        x = (t * 2 + cam * w // 3) % (w - 8)
        frames[t, h // 3 : h // 3 + 8, x : x + 8] = (220, 200, 40)
    return frames


def build_dataset(
    root: Path, n_frames: int = N_FRAMES, wrist_hw: tuple[int, int] | None = None
) -> Path:
    """Write the two-demo dataset at `root` (n_frames per demo); `wrist_hw` adds two wrist
    streams ("left", "right") of that size to each demo."""
    from core.data.polyline import resample_polyline as resample
    from core.data.rope_params import ROPE_PRESETS
    from core.data.store import Dataset
    from core.perception.result import Crossing, Diagnostics, PerceptionResult, PointCloud
    from core.perception.skeleton import Skeleton
    from core.sim.playback import playback

    params = ROPE_PRESETS["rope_a"]
    ds = Dataset.create(root, name="apptest", ropes={"rope_a": params})
    rng = np.random.default_rng(0)
    for i, (demo_id, split, conf, warn) in enumerate(
        [("demo_000", "train", 0.95, []), ("demo_001", "val", 0.35, ["ambiguous crossing"])]
    ):
        nodes, s_over, s_under, pos = loop_rope(params.length, params.radius)
        poses = pull_poses(nodes[0], n_frames)
        wrist = None
        if wrist_hw is not None:
            wrist = {
                c: wrist_frames(n_frames, *wrist_hw, i) for i, c in enumerate(("left", "right"))
            }
        demo = ds.add_demo(demo_id, "rope_a", split, "synthetic", poses, wrist=wrist)
        particles = resample(nodes, params.n_particles)
        crossing = Crossing(s_over, s_under, pos, conf)
        cloud_pts = np.concatenate(
            [
                particles + rng.normal(0, 0.001, particles.shape),
                np.c_[rng.uniform(-0.3, 0.3, (400, 2)), np.zeros(400)],
            ]
        )
        cloud_col = np.concatenate([np.tile([0.85, 0.2, 0.15], (100, 1)), np.full((400, 3), 0.7)])
        res = PerceptionResult(
            particles=particles,
            crossings=[crossing],
            skeleton=Skeleton(nodes=nodes, crossings=[crossing]),
            cloud=PointCloud(cloud_pts, cloud_col),
            diagnostics=Diagnostics(warnings=list(warn)),
        )
        res.to_json(demo.derived_dir / "perception.json")
        pb = playback(particles, poses, params, settle_seconds=0.3)
        pb.save(demo.derived_dir / "playback.npz")
        demo.record_provenance("playback", revision=None)
        _ = i
    return root


@pytest.fixture(scope="session")
def template_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("apptemplate") / "ds")


@pytest.fixture
def dataset(template_dataset: Path, tmp_path: Path) -> Path:
    """A fresh copy per test (tests write revisions and exports)."""
    out = tmp_path / "ds"
    shutil.copytree(template_dataset, out)
    return out


@pytest.fixture(scope="session")
def compare_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The dataset with 48x64 wrist streams and two tiny runs (2 training steps each):
    `tiny-particles` and `tiny-vision`, for the Compare tab."""
    from core.policy.train import TrainOptions, build_config, train_from_source

    ds = build_dataset(tmp_path_factory.mktemp("comparetemplate") / "ds", wrist_hw=(48, 64))
    opts = TrainOptions(steps=2, device="cpu", eval_every=2, progress=False)
    for variant, size in (("particles", None), ("vision", "48x64")):
        cfg = build_config(variant, tiny=True, image_size=size, backbone_weights=None)
        train_from_source(ds, cfg, ds / "runs" / f"tiny-{variant}", opts)
    return ds


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _launched(dataset: Path, **kw) -> Iterator:
    """The inspector as `ropetwin serve` starts it (app.launch), on 127.0.0.1 free ports."""
    from app.launch import launch

    running = launch(dataset, host="127.0.0.1", port=free_port(), api_port=0, **kw)
    try:
        yield running
    finally:
        running.stop()


@pytest.fixture(scope="session")
def launched():
    """`with launched(dataset, token=..., ...) as running:` starts and stops the inspector."""
    return _launched


@pytest.fixture
def running(dataset: Path) -> Iterator:
    """The inspector (viser + REST) on a fresh copy of the dataset."""
    with _launched(dataset) as r:
        yield r
