"""Fuzz targets shared by the property-based tests and benchmarks/fuzz_loaders.py.

Each target feeds one (possibly broken) input to a real loader. A target returns normally or
raises one of the documented errors (`ALLOWED`); anything else escaping is a bug. Seeds are
valid files written by the real writers, so mutations start from realistic bytes.
"""

from __future__ import annotations

import io
import json
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np


def allowed_errors() -> tuple[type[BaseException], ...]:
    from core.data.errors import DemoFormatError
    from core.perception.errors import PerceptionError
    from core.policy.checkpoint import CheckpointMismatchError

    return (DemoFormatError, PerceptionError, CheckpointMismatchError)


class Seeds:
    """Valid example files (bytes) for every target, written once into a temp folder."""

    def __init__(self) -> None:
        import sys

        here = Path(__file__).resolve().parent
        sys.path.insert(0, str(here))
        from make_bad_corpus import good_poses, good_snapshot, write_csv
        from reliability_helpers import build_dataset

        self.dir = Path(tempfile.mkdtemp(prefix="ropetwin-fuzz-"))
        snap = good_snapshot(self.dir / "snap")
        self.snapshot_dir = snap
        self.files: dict[str, bytes] = {
            "cameras.json": (snap / "cameras.json").read_bytes(),
            "rgb.png": (snap / "cam0/rgb.png").read_bytes(),
            "depth.png": (snap / "cam0/depth.png").read_bytes(),
            "mask.png": (snap / "cam0/mask.png").read_bytes(),
        }
        t, p = good_poses(12)
        write_csv(self.dir / "t.csv", t, p)
        self.files["teleop.csv"] = (self.dir / "t.csv").read_bytes()
        buf = io.BytesIO()
        np.savez(buf, t=t, poses=p)
        self.files["teleop.npz"] = buf.getvalue()
        ds = build_dataset(self.dir / "ds", n_demos=1, n_frames=4, static_playback=False)
        self.dataset = ds
        demo = ds / "demos/demo_000"
        self.files["meta.json"] = (demo / "meta.json").read_bytes()
        self.files["perception.json"] = (demo / "derived/perception.json").read_bytes()
        from core.data.store import Dataset

        rev = (
            Dataset.open(ds)
            .demo("demo_000")
            .revisions()
            .append(
                base=None,
                author="seed",
                edits=[{"op": "flip", "crossing": 0}],
                skeleton=np.zeros((3, 3)),
                crossings=[],
                particles=np.zeros((100, 3)),
                code_version="seed",
            )
        )
        self.files["revision.json"] = (demo / "revisions" / f"{rev.number:06d}.json").read_bytes()
        shutil.rmtree(demo / "revisions")

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


# ----------------------------------------------------------------------------- targets
def _work(seeds: Seeds) -> Path:
    return Path(tempfile.mkdtemp(prefix="case-", dir=seeds.dir))


def snapshot_file(seeds: Seeds, name: str, data: bytes) -> None:
    """read_snapshot + decode every image, with one file of the snapshot replaced by `data`."""
    from core.data.snapshot import read_snapshot

    work = _work(seeds)
    try:
        snap_dir = work / "snap"
        shutil.copytree(seeds.snapshot_dir, snap_dir)
        target = snap_dir / ("cameras.json" if name == "cameras.json" else f"cam0/{name}")
        target.write_bytes(data)
        snap = read_snapshot(snap_dir)
        for cam in snap.camera_names:
            snap.rgb(cam), snap.depth(cam), snap.mask(cam)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def teleop_file(seeds: Seeds, suffix: str, data: bytes) -> None:
    """import_teleop (read, validate, resample) on a CSV/NPZ file holding `data`."""
    from core.data.teleop import import_teleop

    work = _work(seeds)
    try:
        f = work / f"teleop{suffix}"
        f.write_bytes(data)
        t, poses = import_teleop(f)
        assert np.all(np.isfinite(poses)) and np.all(np.diff(t) > 0)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def dataset_file(seeds: Seeds, name: str, data: bytes) -> None:
    """Open the dataset like the server does, with meta/perception/revision replaced."""
    from core.data.store import Dataset
    from core.perception.derived import initial_particles, read_perception

    work = _work(seeds)
    try:
        ds_dir = work / "ds"
        shutil.copytree(seeds.dataset, ds_dir)
        demo_dir = ds_dir / "demos/demo_000"
        target = {
            "meta.json": demo_dir / "meta.json",
            "perception.json": demo_dir / "derived/perception.json",
            "revision.json": demo_dir / "revisions/000001.json",
        }[name]
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
        ds = Dataset.open(ds_dir)
        for info in ds.list_demos():
            demo = ds.demo(info.id)
            demo.revisions().list()
            read_perception(demo)
            initial_particles(demo)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def trace(mask: np.ndarray) -> None:
    """trace_mask on any mask: ordered (M, 2) finite paths inside the image, or PerceptionError."""
    from core.perception import trace_mask

    paths = trace_mask(mask)
    h, w = np.asarray(mask).shape[:2]
    for p in paths:
        p = np.asarray(p)
        assert p.ndim == 2 and p.shape[1] == 2 and len(p) >= 1, p.shape
        assert np.all(np.isfinite(p))
        assert p[:, 0].min() >= -1 and p[:, 0].max() <= w and p[:, 1].min() >= -1
        assert p[:, 1].max() <= h


FILE_TARGETS: dict[str, Callable[[Seeds, bytes], None]] = {
    "cameras.json": lambda s, b: snapshot_file(s, "cameras.json", b),
    "rgb.png": lambda s, b: snapshot_file(s, "rgb.png", b),
    "depth.png": lambda s, b: snapshot_file(s, "depth.png", b),
    "mask.png": lambda s, b: snapshot_file(s, "mask.png", b),
    "teleop.csv": lambda s, b: teleop_file(s, ".csv", b),
    "teleop.npz": lambda s, b: teleop_file(s, ".npz", b),
    "meta.json": lambda s, b: dataset_file(s, "meta.json", b),
    "perception.json": lambda s, b: dataset_file(s, "perception.json", b),
    "revision.json": lambda s, b: dataset_file(s, "revision.json", b),
}


# ----------------------------------------------------------------------------- mutations
def mutate_bytes(data: bytes, rng: np.random.Generator) -> bytes:
    """One random byte-level mutation: flip, set, insert, delete, truncate, splice, repeat."""
    b = bytearray(data)
    op = rng.integers(7)
    if not b:
        return bytes(rng.integers(0, 256, rng.integers(1, 64), dtype=np.uint8))
    i = int(rng.integers(len(b)))
    if op == 0:
        b[i] ^= 1 << int(rng.integers(8))
    elif op == 1:
        b[i] = int(rng.choice([0, 255, 0x7F, 0x80, ord("-"), ord("9"), ord("e"), ord('"')]))
    elif op == 2:
        b[i:i] = bytes(rng.integers(0, 256, rng.integers(1, 16), dtype=np.uint8))
    elif op == 3:
        del b[i : i + int(rng.integers(1, 32))]
    elif op == 4:
        b = b[:i]
    elif op == 5:
        j = int(rng.integers(len(b)))
        b[i:i] = b[j : j + int(rng.integers(1, 64))]
    else:
        b = b + b[i:]
    return bytes(b)


def mutate_json(data: bytes, rng: np.random.Generator) -> bytes:
    """A structural mutation of a JSON document (replace one value with something odd)."""
    try:
        doc = json.loads(data)
    except ValueError:
        return mutate_bytes(data, rng)
    odd = [
        None,
        True,
        0,
        -1,
        1e308,
        float("nan"),
        float("inf"),
        "",
        "x" * 100,
        [],
        {},
        [[1, 2], [3]],
        [1, 2, 3],
        {"a": 1},
    ]

    def walk(node, depth=0):
        if isinstance(node, dict) and node and (depth < 1 or rng.random() < 0.7):
            k = list(node)[int(rng.integers(len(node)))]
            if rng.random() < 0.15:
                del node[k]
            elif rng.random() < 0.5 and isinstance(node[k], (dict, list)):
                walk(node[k], depth + 1)
            else:
                node[k] = odd[int(rng.integers(len(odd)))]
        elif isinstance(node, list) and node:
            i = int(rng.integers(len(node)))
            if rng.random() < 0.5 and isinstance(node[i], (dict, list)):
                walk(node[i], depth + 1)
            elif rng.random() < 0.2:
                del node[i]
            else:
                node[i] = odd[int(rng.integers(len(odd)))]

    walk(doc)
    return json.dumps(doc, allow_nan=True).encode()


def mutate(name: str, data: bytes, rng: np.random.Generator) -> bytes:
    out = data
    for _ in range(int(rng.integers(1, 4))):
        if name.endswith(".json") and rng.random() < 0.7:
            out = mutate_json(out, rng)
        else:
            out = mutate_bytes(out, rng)
    return out
