"""Demo-store and export benchmarks: list/open a 1,000-demo dataset, export throughput.

One full-size demo is written with the store's writer (4-view 640x480 RGB-D snapshot, 10 s of
teleop at 30 Hz, two 224x224 wrist streams, a 100-particle playback); the large dataset is
made of copies of it whose meta.json/teleop.npz are real files and whose snapshot, wrist and
derived files are hard links (so listing/opening cost is measured, not disk capacity).

    .venv/bin/python benchmarks/data_bench.py [--demos 1000] [--export-demos 20]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from core.data.snapshot import CameraInfo, read_snapshot
from core.data.store import Dataset
from core.export.exporter import export_dataset

FPS = 30


def _cameras(n: int = 4, w: int = 640, h: int = 480) -> list[CameraInfo]:
    K = np.array([[500.0, 0, w / 2], [0, 500.0, h / 2], [0, 0, 1]])
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = [0.2 * np.cos(a), 0.2 * np.sin(a), 0.6]
        cams.append(CameraInfo(f"view{i}", w, h, K, T, 1000.0))
    return cams


def _poses(T: int) -> np.ndarray:
    s = np.linspace(0, 1, T)
    p = np.zeros((T, 16))
    for arm in (0, 1):
        b = 8 * arm
        p[:, b] = 0.3 * s - 0.15 + 0.3 * arm
        p[:, b + 1] = 0.05 * np.sin(6 * s)
        p[:, b + 2] = 0.05 + 0.05 * s
        p[:, b + 3 : b + 7] = np.stack(
            [np.zeros(T), np.zeros(T), np.sin(0.3 * s), np.cos(0.3 * s)], 1
        )
        p[:, b + 7] = (s < 0.3).astype(float)
    return p


def make_template(root: Path, seconds: float = 10.0) -> Dataset:
    """A dataset with one realistic demo 'tmpl' (with a playback)."""
    rng = np.random.default_rng(0)
    cams = _cameras()
    T = int(seconds * FPS)
    snap = {
        "cameras": cams,
        "rgb": {c.name: rng.integers(0, 255, (c.height, c.width, 3), np.uint8) for c in cams},
        "depth_m": {c.name: rng.uniform(0.4, 0.8, (c.height, c.width)) for c in cams},
        "mask": None,
    }
    yy, xx = np.mgrid[0:224, 0:224]
    frames = np.empty((T, 224, 224, 3), np.uint8)
    for t in range(T):
        frames[t, ..., 0] = (xx + t) % 256
        frames[t, ..., 1] = (yy * 2 + t) % 256
        frames[t, ..., 2] = 90
    ds = Dataset.create(root, "bench", {"rope_a": {"length": 1.0, "radius": 0.005}})
    demo = ds.add_demo(
        "tmpl",
        "rope_a",
        "train",
        "synthetic",
        _poses(T),
        snapshot=snap,
        wrist={"left": frames, "right": frames[:, ::-1].copy()},
    )
    parts = np.cumsum(rng.normal(0, 1e-3, (T, 100, 3)), axis=0).astype(np.float32)
    demo.derived_dir.mkdir(exist_ok=True)
    np.savez(demo.derived_dir / "playback.npz", particles=parts)
    demo.record_provenance("playback", revision=None)
    return ds


def clone(ds: Dataset, n: int, splits=("train", "val", "test")) -> None:
    """n copies of demo 'tmpl': own meta.json/teleop.npz, hard links for everything else."""
    src = ds.demos_dir / "tmpl"
    meta = json.loads((src / "meta.json").read_text())
    ids: dict[str, list[str]] = {}
    for i in range(n):
        did = f"demo_{i:05d}"
        dst = ds.demos_dir / did
        for dirpath, _, files in os.walk(src):
            rel = Path(dirpath).relative_to(src)
            (dst / rel).mkdir(parents=True, exist_ok=True)
            for f in files:
                if rel == Path(".") and f in ("meta.json", "teleop.npz"):
                    continue
                os.link(Path(dirpath) / f, dst / rel / f)
        shutil.copyfile(src / "teleop.npz", dst / "teleop.npz")
        split = splits[i % len(splits)]
        (dst / "meta.json").write_text(json.dumps({**meta, "id": did, "split": split}))
        ids.setdefault(split, []).append(did)
    doc = json.loads((ds.path / "dataset.json").read_text())
    doc["splits"] = ids
    (ds.path / "dataset.json").write_text(json.dumps(doc))
    shutil.rmtree(src)


def _time(fn, repeats: int = 3) -> tuple[float, float, float]:
    """(median wall s, half range of wall s, median CPU s of this process) over `repeats`."""
    ts, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(ts), (max(ts) - min(ts)) / 2, statistics.median(cpu)


def bench_listing(n: int, work: Path) -> list[tuple[str, float, float, float]]:
    ds = make_template(work / "big")
    clone(ds, n)
    rows = []
    rows.append(("open dataset (dataset.json)", *_time(lambda: Dataset.open(work / "big"))))

    def listing():
        infos = Dataset.open(work / "big").list_demos()
        assert len(infos) == n

    rows.append((f"list_demos, {n} demos (meta.json only)", *_time(listing)))

    def open_all():
        d = Dataset.open(work / "big")
        for info in d.list_demos():
            demo = d.demo(info.id)
            assert demo.meta.n_frames > 0
            demo.poses()

    rows.append((f"open {n} demos + read teleop.npz", *_time(open_all)))

    def snapshots():
        d = Dataset.open(work / "big")
        for did in d.demo_ids():
            read_snapshot(d.demos_dir / did / "snapshot")

    rows.append((f"validate {n} snapshots (4 views, headers only)", *_time(snapshots)))
    shutil.rmtree(work / "big")
    return rows


def bench_export(n: int, work: Path) -> list[tuple[str, float, float, float]]:
    ds = make_template(work / "exp")
    clone(ds, n)
    rows = []
    for fmt in ("lerobot", "act-hdf5", "npz"):
        times, cpu = [], []
        for r in range(2):
            out = work / f"out-{fmt}-{r}"
            t0, c0 = time.perf_counter(), time.process_time()
            res = export_dataset(ds, out, fmt, progress=False)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            assert res.n_episodes == n
            shutil.rmtree(out)
        med = statistics.median(times)
        name = f"export {fmt}: {n} demos x 300 frames, 2 wrist cams"
        rows.append((name, med, n / med, statistics.median(cpu) / n))
    shutil.rmtree(work / "exp")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, default=1000, help="demos in the listing benchmark")
    ap.add_argument("--export-demos", type=int, default=20, help="demos in the export benchmark")
    ap.add_argument("--workdir", type=Path, default=None, help="scratch folder (default: tmp)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="data_bench_", dir=args.workdir))
    try:
        print(
            f"machine: {platform.node()} {platform.processor() or platform.machine()}, "
            f"{os.cpu_count()} CPUs"
        )
        print("| operation | median wall (s) | +/- (half range, 3 runs) | CPU (s) |")
        print("|---|---|---|---|")
        for name, t, spread, cpu in bench_listing(args.demos, work):
            print(f"| {name} | {t:.3f} | {spread:.3f} | {cpu:.3f} |")
        print()
        print("| export | median wall (s) | demos/s (wall) | CPU s per demo |")
        print("|---|---|---|---|")
        for name, t, rate, cpu in bench_export(args.export_demos, work):
            print(f"| {name} | {t:.2f} | {rate:.2f} | {cpu:.2f} |")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
