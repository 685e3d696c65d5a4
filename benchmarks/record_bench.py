"""Time of "Record to Rerun" (`app.ui.recording.record_demo`) on a 1,800-frame demo: a rope
of 100 particles, two grippers, the human's chunk and one policy's chunk at every frame.

Issue 20 item 1: about 6 `rr.log` calls per frame before, one `send_columns` per entity
after. Run once per code tree, the same script, with that tree first on the path:

    PYTHONPATH=OLD .venv/bin/python benchmarks/record_bench.py --label before
    PYTHONPATH=NEW .venv/bin/python benchmarks/record_bench.py --label after

Each run adds its numbers under its label to benchmarks/results/record_bench.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_machine import describe

RESULTS = Path(__file__).resolve().parent / "results" / "record_bench.json"


def make_demo(root: Path, n_frames: int):
    """A dataset of one demo with a playback of `n_frames` written directly (a slow random
    walk of the rope and grippers: the recording reads files, it does not simulate)."""
    from core.data.rope_params import ROPE_PRESETS
    from core.data.store import Dataset
    from core.sim.playback import PlaybackResult

    rng = np.random.default_rng(0)
    params = ROPE_PRESETS["rope_a"]
    ds = Dataset.create(root, name="record-bench", ropes={"rope_a": params})
    poses = np.zeros((n_frames, 16))
    walk = np.cumsum(rng.normal(0, 1e-3, (n_frames, 2, 3)), axis=0)
    for arm in (0, 1):
        poses[:, 8 * arm : 8 * arm + 3] = walk[:, arm] + (0.2 * arm, 0, 0.1)
        poses[:, 8 * arm + 3 : 8 * arm + 7] = (1.0, 0.0, 0.0, 0.0)
        poses[:, 8 * arm + 7] = (np.arange(n_frames) // 200) % 2
    demo = ds.add_demo("demo_000", "rope_a", "train", "synthetic", poses)
    base = np.c_[np.linspace(-0.4, 0.4, 100), np.zeros(100), np.full(100, params.radius)]
    drift = np.cumsum(rng.normal(0, 2e-4, (n_frames, 1, 3)), axis=0)
    gp = np.concatenate([poses[:, None, 0:7], poses[:, None, 8:15]], axis=1)  # (T, 2, 7) xyz + xyzw
    PlaybackResult(
        particles=(base[None] + drift).astype(np.float32),
        gripper_poses=gp.astype(np.float32),
        openness=poses[:, [7, 15]].astype(np.float32),
        grasped=np.zeros((n_frames, 2), bool),
    ).save(demo.derived_dir / "playback.npz")
    return demo


def series_for(n_frames: int):
    from app.server.compare import ChunkSeries

    rng = np.random.default_rng(1)
    chunks = rng.normal(0, 0.01, (n_frames, 20, 16))
    return ChunkSeries("bench", "particles", chunks, np.zeros(n_frames), np.zeros(n_frames))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--label", required=True, help="name of this code tree's numbers")
    ap.add_argument("--frames", type=int, default=1800, help="frames in the demo")
    ap.add_argument("--repeats", type=int, default=3, help="recordings timed (median kept)")
    args = ap.parse_args()
    from app.ui.recording import record_demo

    with tempfile.TemporaryDirectory() as tmp:
        demo = make_demo(Path(tmp) / "ds", args.frames)
        series = {"particles": series_for(args.frames)}
        record_demo(demo, Path(tmp) / "warm.rrd", series=series)  # imports, first chunk
        wall, cpu, size = [], [], 0
        for i in range(args.repeats):
            out = Path(tmp) / f"r{i}.rrd"
            t0, c0 = time.perf_counter(), time.process_time()
            record_demo(demo, out, series=series)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            size = out.stat().st_size
    result = {
        "frames": args.frames,
        "wall_s_median": round(statistics.median(wall), 4),
        "cpu_s_median": round(statistics.median(cpu), 4),
        "wall_s": [round(w, 4) for w in wall],
        "rrd_bytes": size,
        "load_average_1min": round(os.getloadavg()[0], 2),
        "cpus": os.cpu_count(),
        "machine": describe(),
        "when": time.strftime("%Y-%m-%d %H:%M %Z"),
    }
    print(json.dumps({args.label: result}, indent=2))
    doc = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    doc[args.label] = result
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
