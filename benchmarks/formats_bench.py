"""File-format costs before/after issue 20 items 2-3: encoding the wrist streams at import, a
LeRobot export (re-encoded mp4v before, H.264 stream copy after), and opening a demo's
perception result (the cloud as JSON lists before, an .npz beside the JSON after).

Run once per code tree, the same script, with that tree first on the path:

    PYTHONPATH=OLD .venv/bin/python benchmarks/formats_bench.py --label before
    PYTHONPATH=NEW .venv/bin/python benchmarks/formats_bench.py --label after

Each run adds its numbers under its label to benchmarks/results/formats_bench.json.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_machine import describe
from data_bench import clone, make_template  # noqa: E402 (the same 300-frame demo)


def _median(fn, repeats: int) -> tuple[float, float]:
    """(median wall s, median CPU s of this process)."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def bench_wrist(work: Path) -> dict[str, float]:
    from core.data.video import write_mp4

    yy, xx = np.mgrid[0:224, 0:224]
    frames = np.empty((300, 224, 224, 3), np.uint8)
    for t in range(300):
        frames[t, ..., 0] = (xx + t) % 256
        frames[t, ..., 1] = (yy * 2 + t) % 256
        frames[t, ..., 2] = 90
    wall, cpu = _median(lambda: write_mp4(work / "w.mp4", frames), 3)
    return {
        "encode 300 frames 224x224 (s)": wall,
        "encode CPU (s)": cpu,
        "stream size (kB)": (work / "w.mp4").stat().st_size / 1e3,
    }


def bench_export(work: Path, n: int) -> dict[str, float]:
    from core.export.exporter import export_dataset

    ds = make_template(work / "exp")
    clone(ds, n)
    res = {}
    wall, cpu = [], []
    for r in range(2):
        out = work / f"lr-{r}"
        t0, c0 = time.perf_counter(), time.process_time()
        export_dataset(ds, out, "lerobot", progress=False)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        videos = sum(f.stat().st_size for f in (out / "videos").rglob("*.mp4"))
        shutil.rmtree(out)
    res[f"lerobot export, {n} demos x 300 frames, 2 cams (s)"] = statistics.median(wall)
    res["lerobot export CPU per demo (s)"] = statistics.median(cpu) / n
    res["lerobot export videos (MB)"] = videos / 1e6
    shutil.rmtree(work / "exp")
    return res


def bench_open_perception(work: Path, n_cloud: int) -> dict[str, float]:
    from core.data.store import Dataset
    from core.perception.derived import read_perception, write_perception
    from core.perception.result import Diagnostics, PerceptionResult, PointCloud
    from core.perception.skeleton import Skeleton

    rng = np.random.default_rng(0)
    ds = Dataset.create(work / "p", "p", {"rope_a": {"length": 1.0, "radius": 0.005}})
    demo = ds.add_demo(
        "d", "rope_a", "train", "synthetic", np.tile([0, 0, 0, 0, 0, 0, 1, 1.0], (5, 2))
    )
    nodes = np.cumsum(rng.normal(0, 0.003, (517, 3)), axis=0)
    cloud = PointCloud(rng.uniform(-0.4, 0.4, (n_cloud, 3)), rng.uniform(0, 1, (n_cloud, 3)))
    res = PerceptionResult(nodes[::5][:100], [], Skeleton(nodes), cloud, Diagnostics())
    write_perception(demo, res)
    size = sum(
        f.stat().st_size for f in demo.derived_dir.glob("perception*") if "summary" not in f.name
    )
    wall, cpu = _median(lambda: read_perception(ds.demo("d")), 20)
    return {
        f"open a demo's perception, {n_cloud} cloud points (s)": wall,
        "perception files on disk (kB)": size / 1e3,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--label", required=True, help="key for this run, e.g. before / after")
    ap.add_argument("--export-demos", type=int, default=10, help="demos in the export")
    ap.add_argument("--cloud", type=int, default=11_000, help="fused-cloud points (~0.5 MB JSON)")
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/formats_bench.json"))
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="formats_bench_"))
    try:
        row = {
            "machine": describe(),
            "load_start": os.getloadavg()[0],
            "time": time.strftime("%Y-%m-%d %H:%M"),
        }
        row.update(bench_wrist(work))
        row.update(bench_open_perception(work, args.cloud))
        row.update(bench_export(work, args.export_demos))
        row["load_end"] = os.getloadavg()[0]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    doc = json.loads(args.json.read_text()) if args.json.exists() else {}
    doc[args.label] = row
    args.json.write_text(json.dumps(doc, indent=2) + "\n")
    for k, v in row.items():
        print(f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}")


if __name__ == "__main__":
    main()
