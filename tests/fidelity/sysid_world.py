"""A constructed world for the system-identification tests: the twin itself with parameters
that differ from the dataset's nominal ones (6x stiffer, friction 0.25 instead of 0.6).

Three demos drag one end of a straight rope across the table; each has later snapshots at
frames 15, 30 and 44 whose "perceived" rope is the world's rope there (written as the
perception cache a real snapshot gets, so the tests do not depend on perception's accuracy),
and ground_truth/world_particles.npy. Two are train demos, one is a val demo (outside the fit).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from core.data.rope_params import ROPE_PRESETS

NOMINAL = ROPE_PRESETS["rope_a"].with_(n_particles=30, name="rope_t")
WORLD = NOMINAL.with_(bend_stiffness=6e-4, twist_stiffness=6e-4, friction=0.25)
SNAP_FRAMES = (15, 30, 44)


def drag(pts: np.ndarray, end: int, frames: int = 45, side=0.25, fwd=0.1, h=0.03) -> np.ndarray:
    """The left gripper closes on rope end `end` at frame 2 and drags it across the table."""
    from core.sim.scenes import PARK_RIGHT, pose16

    a = pts[end]
    out = []
    for t in range(frames):
        s = min(1.0, max(0.0, (t - 3) / 30))
        s = s * s * (3 - 2 * s)
        p = a + np.array([fwd * s, side * s, h * min(1.0, 4 * s)])
        out.append(pose16(p, 0.0 if t >= 2 else 1.0, PARK_RIGHT, 1.0))
    return np.array(out)


def _tiny_snapshot() -> dict:
    from core.data.snapshot import CameraInfo

    K = np.array([[8.0, 0, 4], [0, 8.0, 4], [0, 0, 1]])
    T = np.eye(4)
    T[:3, 3] = [0, 0, 1.0]
    T[1, 1] = T[2, 2] = -1.0  # looking down
    cam = CameraInfo("top", 8, 8, K, T)
    return {
        "cameras": [cam],
        "rgb": {"top": np.zeros((8, 8, 3), np.uint8)},
        "depth_m": {"top": np.ones((8, 8))},
        "mask": None,
    }


def _result(particles: np.ndarray):
    from core.perception.result import Diagnostics, PerceptionResult, PointCloud
    from core.perception.skeleton import Skeleton

    p = np.asarray(particles, np.float64)
    return PerceptionResult(
        particles=p,
        crossings=[],
        skeleton=Skeleton(nodes=p, crossings=[]),
        cloud=PointCloud(p.copy(), np.tile([0.85, 0.2, 0.15], (len(p), 1))),
        diagnostics=Diagnostics(),
    )


def _write_later_perception(demo, frame: int, particles: np.ndarray) -> None:
    from core.data.later_snapshots import later_snapshot_dir
    from core.fidelity.observations import _snapshot_key

    out = demo.derived_dir / "snapshots" / str(frame)
    _result(particles).to_json(out / "perception.json", include_cloud=False)
    key = {"snapshot": _snapshot_key(later_snapshot_dir(demo.path, frame)), "segmenter": "auto"}
    (out / "key.json").write_text(json.dumps(key))


def build_world_dataset(root: Path):
    """The dataset (rope "rope_t" with the nominal parameters; "rope_u" has one demo and no
    observations); returns it."""
    from core.data.store import Dataset
    from core.sim.playback import batch_playback
    from core.sim.scenes import straight_layout

    ds = Dataset.create(root, ropes={"rope_t": NOMINAL, "rope_u": ROPE_PRESETS["rope_b"]})
    pts = straight_layout(NOMINAL, 30)
    trajs = {
        "fit_0": drag(pts, 0),
        "fit_1": drag(pts, 0, side=-0.25, fwd=0.2),
        "held_0": drag(pts, -1, fwd=-0.15),
    }
    world = batch_playback([pts] * 3, list(trajs.values()), WORLD, device="cpu")
    for (demo_id, traj), w in zip(trajs.items(), world, strict=True):
        demo = ds.add_demo(
            demo_id,
            "rope_t",
            "val" if demo_id.startswith("held") else "train",
            "synthetic",
            traj,
            ground_truth={"world_particles": w.particles.astype(np.float64)},
            later_snapshots={f: _tiny_snapshot() for f in SNAP_FRAMES},
        )
        _result(pts).to_json(demo.derived_dir / "perception.json")
        for f in SNAP_FRAMES:
            _write_later_perception(demo, f, w.particles[f])
    lonely = ds.add_demo("plain", "rope_u", "train", "synthetic", trajs["fit_0"])
    _result(straight_layout(ROPE_PRESETS["rope_b"], 30)).to_json(
        lonely.derived_dir / "perception.json"
    )
    return ds
