"""Build a tiny dataset with the writer API, correct one demo, export all three formats.

.venv/bin/python examples/data_export.py [--out /tmp/ropetwin_export]
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

from core.data.snapshot import CameraInfo
from core.data.store import Dataset
from core.export.exporter import export_dataset


def build(root: Path, n_demos: int = 4, T: int = 30, n: int = 100) -> Dataset:
    ds = Dataset.create(root, "tiny", {"rope_a": {"length": 1.0, "radius": 0.005}})
    K = np.array([[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]])
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1, -1])
    pose[2, 3] = 0.6
    cams = [CameraInfo("top", 64, 48, K, pose, 1000.0)]
    rng = np.random.default_rng(0)
    for i in range(n_demos):
        poses = np.zeros((T, 16))
        poses[:, [6, 14]] = 1.0  # identity quaternions (xyzw)
        poses[:, 0] = np.linspace(-0.1, 0.0, T)
        poses[:, 8] = np.linspace(0.1, 0.2, T)
        poses[:, [7, 15]] = 1.0
        demo = ds.add_demo(
            f"demo_{i:03d}",
            "rope_a",
            ("train", "train", "val", "test")[i % 4],
            "synthetic",
            poses,
            snapshot={
                "cameras": cams,
                "rgb": {"top": rng.integers(0, 255, (48, 64, 3), np.uint8)},
                "depth_m": {"top": np.full((48, 64), 0.6)},
            },
            wrist={c: rng.integers(0, 255, (T, 32, 32, 3), np.uint8) for c in ("left", "right")},
        )
        # stand-in for `ropetwin process`: a playback of a straight rope
        line = np.stack([np.linspace(-0.5, 0.5, n), np.zeros(n), np.full(n, 0.005)], 1)
        demo.derived_dir.mkdir(exist_ok=True)
        np.savez(demo.derived_dir / "playback.npz", particles=np.repeat(line[None], T, 0))
        demo.record_provenance("playback", revision=None)
    # a correction of demo_001 (its playback is now stale: the manifest will say so)
    d = ds.demo("demo_001")
    d.revisions().append(
        None, "example", [{"op": "shift", "dz": 0.01}], np.zeros((5, 3)), [], np.full((n, 3), 0.01)
    )
    d.set_review("reviewed", by="example")
    return ds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/ropetwin_export"))
    args = ap.parse_args()
    shutil.rmtree(args.out, ignore_errors=True)
    ds = build(args.out / "dataset")
    for fmt in ("lerobot", "act-hdf5", "npz"):
        res = export_dataset(ds, args.out / fmt, fmt, progress=False)
        print(f"{fmt:9s} -> {res.path} ({res.n_episodes} episodes, {res.seconds:.2f} s)")
    info = json.loads((args.out / "lerobot" / "meta" / "info.json").read_text())
    print("lerobot features:", {k: v["shape"] for k, v in info["features"].items()})
    man = json.loads((args.out / "npz" / "ropetwin_manifest.json").read_text())
    for e in man["episodes"]:
        print(f"  {e['id']}: revision {e['revision']}, warnings {e['warnings']}")


if __name__ == "__main__":
    main()
