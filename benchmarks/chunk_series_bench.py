"""The inspector's policy comparison on CPU -> JSON.

Two measurements, on full-size policies (randomly initialised: timing does not depend on the
weights):

- `batch`: chunks at the first `--frames` frames, one frame per forward pass vs
  `predict_chunks` batches.
- `inspector`: what a person waits for after picking a run in the Compare tab
  (`InspectorService.chunk_series`, a fresh service as after a server start):
  stored (the run folder holds the demo's series, as training / `ropetwin series` leave it)
  vs missing (a new revision's particle series, or a demo no series was stored for), where it
  is computed here from the viewed frame outwards: time to the first chunks, and to the whole
  series (vision: measured over `--vision-frames` frames and extrapolated to the demo).

python benchmarks/chunk_series_bench.py --out benchmarks/results/chunk_series_inspector.json
python benchmarks/chunk_series_bench.py --mode batch --dataset sessions/paper --demo synth_0090

Without --dataset a demo is built in a temp folder: `--demo-frames` frames (default 140, as
synth_0002), two 640x480 wrist MP4s, a 100-particle playback (sizes matter, content does not).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_machine import describe

from core.data.store import Dataset  # noqa: E402
from core.policy.configuration_act import ACTConfig  # noqa: E402
from core.policy.modeling_act import ACTPolicy  # noqa: E402
from core.policy.run import PolicyRun, predict_chunk, predict_chunks  # noqa: E402


def build_demo(root: Path, n: int, hw: tuple[int, int]) -> Path:
    """A dataset with one demo `bench`: smooth poses, moving wrist images, a playback."""
    from core.data.rope_params import ROPE_PRESETS
    from core.sim.playback import PlaybackResult

    ds = Dataset.create(root, name="bench", ropes={"rope_a": ROPE_PRESETS["rope_a"]})
    t = np.linspace(0, 1, n)
    poses = np.zeros((n, 16))
    for arm, off in ((0, -0.2), (1, 0.2)):
        poses[:, 8 * arm] = off + 0.1 * np.sin(2 * np.pi * t)
        poses[:, 8 * arm + 1] = 0.1 * np.cos(2 * np.pi * t)
        poses[:, 8 * arm + 2] = 0.05 + 0.05 * t
        poses[:, 8 * arm + 3] = 1.0
        poses[:, 8 * arm + 7] = t < 0.5
    h, w = hw
    y, x = np.mgrid[0:h, 0:w]
    frames = np.stack(
        [np.stack([(x + 3 * i) % 256, (y + i) % 256, (x + y) % 256], -1) for i in range(n)]
    ).astype(np.uint8)
    demo = ds.add_demo(
        "bench",
        "rope_a",
        "test",
        "synthetic",
        poses,
        wrist={"left": frames, "right": frames[:, ::-1].copy()},
    )
    s = np.linspace(0, 0.6, 100)
    parts = np.stack(
        [
            np.c_[s + 0.01 * np.sin(i / 9), 0.02 * np.sin(6 * s), np.full(100, 0.01)]
            for i in range(n)
        ]
    )
    PlaybackResult(
        particles=parts.astype(np.float32),
        gripper_poses=np.zeros((n, 2, 7), np.float32),
        openness=np.ones((n, 2), np.float32),
        grasped=np.zeros((n, 2), bool),
    ).save(demo.derived_dir / "playback.npz")
    demo.record_provenance("playback", revision=None)  # the playback is current
    return root


def make_run(run_dir: Path, variant: str) -> None:
    """A run folder (config.json + model.safetensors) of a randomly initialised policy."""
    from core.policy.checkpoint import save_weights

    run_dir.mkdir(parents=True, exist_ok=True)
    cfg = ACTConfig(variant=variant)
    cfg.save(run_dir / "config.json")
    save_weights(run_dir / "model.safetensors", ACTPolicy(cfg), cfg)


def bench_batch(dataset: Path, demo_id: str, n_frames: int, batch_size: int) -> list[dict]:
    demo = Dataset.open(dataset).demo(demo_id)
    rows = []
    for variant in ("particles", "vision"):
        cfg = ACTConfig(variant=variant)
        run = PolicyRun(Path("."), cfg, ACTPolicy(cfg).eval(), torch.device("cpu"))
        frames = list(range(min(n_frames, len(demo.poses()))))
        predict_chunks(run, demo, frames[:2], batch_size)  # warm-up, input caches
        t0 = time.perf_counter()
        one = np.stack([predict_chunk(run, demo, t) for t in frames])
        t_one = time.perf_counter() - t0
        t0 = time.perf_counter()
        many = predict_chunks(run, demo, frames, batch_size)
        t_many = time.perf_counter() - t0
        rows.append(
            {
                "variant": variant,
                "frames": len(frames),
                "ms_per_frame_one_by_one": 1e3 * t_one / len(frames),
                "ms_per_frame_batched": 1e3 * t_many / len(frames),
                "batch_size": batch_size,
                "speedup": t_one / t_many,
                "max_abs_diff": float(np.abs(one - many).max()),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


class _Enough(Exception):
    """Stops a series computation once enough frames are timed."""


def _time_missing(run, run_dir: Path, inputs, row: dict, view_frame: int, vision_frames: int):
    """Compute the series here from the viewed frame outwards (as the tab does): time to the
    first chunks and to the whole series (vision: extrapolated from `vision_frames`)."""
    from core.policy.series import compute_series

    n, variant = inputs.n_frames, inputs.variant
    t0 = time.perf_counter()
    marks: list[tuple[int, float]] = []
    limit = n if variant == "particles" else min(vision_frames, n)

    def partial(p, t0=t0, marks=marks, limit=limit):
        marks.append((p.done, time.perf_counter() - t0))
        if p.done >= limit:
            raise _Enough

    try:
        s = compute_series(
            run, run_dir.name, inputs, on_partial=partial, partial_every_s=0, focus=view_frame
        )
        total = time.perf_counter() - t0
    except _Enough:
        s, total = None, None
    first_done, first_s = marks[0]
    row["missing_first_chunks_s"] = round(first_s, 3)
    row["missing_first_chunks_frames"] = first_done
    if total is None:  # extrapolate from the frames timed after the first
        done, t_last = marks[-1]
        per = (t_last - first_s) / max(done - first_done, 1)
        row["missing_ms_per_frame"] = round(1e3 * per, 1)
        row["missing_full_s_extrapolated"] = round(first_s + per * (n - first_done), 1)
        row["missing_frames_timed"] = done
    else:
        row["missing_full_s"] = round(total, 3)
        row["missing_ms_per_frame"] = round(1e3 * total / n, 1)
    print(json.dumps(row), flush=True)
    return s


def bench_inspector(
    dataset: Path, demo_id: str, view_frame: int, vision_frames: int, stored_only: bool
) -> list:
    from app.server.service import InspectorService
    from core.policy import series_store
    from core.policy.run import load_run
    from core.policy.series import inputs_from_demo
    from core.policy.series_store import SeriesStore

    rows = []
    for variant in ("particles", "vision"):
        run_dir = dataset / "runs" / f"bench-{variant}"
        make_run(run_dir, variant)
        demo = Dataset.open(dataset).demo(demo_id)
        n = len(demo.poses())
        run = load_run(run_dir)
        inputs = inputs_from_demo(run.config, demo)
        row: dict = {"variant": variant, "demo_frames": n, "view_frame": view_frame}
        s = None
        if not stored_only:
            s = _time_missing(run, run_dir, inputs, row, view_frame, vision_frames)
        # stored: the run folder holds the demo's series (a zero series of the right shape
        # where the real one was not computed above: the read path does not depend on values)
        if s is None:
            from core.policy.series import ChunkSeries

            k = run.config.chunk_size
            s = ChunkSeries(
                run_dir.name, variant, np.zeros((n, k, 16), np.float32), np.zeros(n), np.zeros(n)
            )
        SeriesStore(run_dir).save(s, inputs)
        side = run_dir / "series" / series_store.WEIGHTS_KEY_FILE
        for label in ("stored_pick_first_s", "stored_pick_s"):
            if label == "stored_pick_first_s":  # the run folder just arrived: weights hashed
                side.unlink(missing_ok=True)
            series_store._hash_files.cache_clear()  # as in a freshly started server
            service = InspectorService(dataset)
            t0 = time.perf_counter()
            job = service.chunk_series(run_dir.name, demo_id, None, focus=view_frame)
            job.wait()
            row[label] = round(time.perf_counter() - t0, 4)
            row["stored_origin"] = job.result.origin if job.result is not None else job.error
        row["weights_mb"] = round((run_dir / "model.safetensors").stat().st_size / 2**20, 1)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument(
        "--mode", choices=("inspector", "batch"), default="inspector", help="what to time"
    )
    ap.add_argument("--dataset", type=Path, default=None, help="dataset folder (default: built)")
    ap.add_argument("--demo", default="bench", help="demo id (with --dataset)")
    ap.add_argument("--demo-frames", type=int, default=140, help="frames of the built demo")
    ap.add_argument("--frames", type=int, default=32, help="batch mode: frames timed per mode")
    ap.add_argument("--batch-size", type=int, default=16, help="batch mode: frames per pass")
    ap.add_argument("--view-frame", type=int, default=70, help="inspector: the frame on screen")
    ap.add_argument("--vision-frames", type=int, default=6, help="inspector: vision frames timed")
    ap.add_argument(
        "--stored-only", action="store_true", help="inspector: time only the stored pick"
    )
    ap.add_argument("--out", type=Path, default=Path("chunk_series_bench.json"), help="JSON out")
    args = ap.parse_args()
    torch.manual_seed(0)
    res = {
        "machine": f"{describe()}, {torch.get_num_threads()} torch threads",
        "load_average_start": os.getloadavg(),
        "mode": args.mode,
    }
    with tempfile.TemporaryDirectory() as tmp:
        dataset, demo_id = args.dataset, args.demo
        if dataset is None or args.mode == "inspector":  # inspector mode writes runs: a copy
            dataset, demo_id = build_demo(Path(tmp) / "ds", args.demo_frames, (480, 640)), "bench"
        if args.mode == "batch":
            res["rows"] = bench_batch(dataset, demo_id, args.frames, args.batch_size)
        else:
            res["rows"] = bench_inspector(
                dataset, demo_id, args.view_frame, args.vision_frames, args.stored_only
            )
    res["load_average_end"] = os.getloadavg()
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
