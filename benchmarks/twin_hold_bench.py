"""Does the twin hold a resting rope where the world does, and how far does it drift from it?

Two measures the accuracy probes of core.sim.accuracy do not make, on a dataset generated with
the VBD world (ground_truth/world_particles.npy, world_rope.json):

- **hold**: each demo's settled world rope (ground_truth/particles100) replayed with the grippers
  parked for `--hold-seconds`, no settle: the twin's mean distance from where it lay, at frame 0
  and after 1/3 s, 1 s and the whole hold. The world holds these ropes within 0.1 mm until its
  grippers touch them (its own frames before the first grasp); plus one constant-curvature arc
  (radius 0.15 m, catalogue rope_a) on the twin and on the world rope (core.synth.world_rope).
- **drift**: the demo's teleoperation replayed from that true start (physics only, as
  benchmarks/fidelity_bench.py does) vs the world rope: at frame 0 (after the 0.5 s settle),
  at the end of the first macro action (the first later snapshot) and the mean over frames.

Run from the checkout to measure (the twin is whatever `core.sim` is on the path first):

    PYTHONPATH=$PWD .venv/bin/python benchmarks/twin_hold_bench.py \\
        --dataset sessions/paper_fidelity --json benchmarks/results/twin_hold.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import time
from pathlib import Path

import numpy as np

ARC_RADIUS = 0.15  # [m]
HOLD_MARKS_S = (0.0, 1.0 / 3.0, 1.0)  # plus the whole hold


def _load() -> str:
    return " ".join(f"{v:.1f}" for v in os.getloadavg())


def _commit() -> str:
    import core

    root = Path(core.__file__).resolve().parents[1]
    out = subprocess.run(
        ["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    )
    return f"{out.stdout.strip() or '?'} ({root})"


def arc(params, n: int = 100) -> np.ndarray:
    """A constant-curvature arc of the rope's length lying on the table."""
    th = np.linspace(0.0, params.length / ARC_RADIUS, n)
    z = np.full(n, params.radius + 2e-4)
    return np.stack([ARC_RADIUS * np.cos(th), ARC_RADIUS * np.sin(th), z], axis=1)


def hold_curve(start: np.ndarray, frames: np.ndarray, fps: float) -> list[float]:
    """Mean distance [mm] of the rope from `start` at each mark and at the last frame."""
    from core.fidelity.rope_distance import rope_distance

    idx = [min(len(frames) - 1, round(t * fps)) for t in HOLD_MARKS_S] + [len(frames) - 1]
    return [round(rope_distance(start, frames[k]).mean * 1000.0, 2) for k in idx]


def parked(poses: np.ndarray, frames: int) -> np.ndarray:
    """The demo's first gripper command held for `frames` frames (the grippers stay away)."""
    return np.repeat(np.asarray(poses[:1]), frames, axis=0)


def twin_params(params, override: dict | None):
    """The twin's parameters: the catalogue's, with `override` (e.g. fitted values) put in."""
    import dataclasses

    return dataclasses.replace(params, **override) if override else params


def demo_rows(ds, hold_frames: int, override: dict | None = None) -> list[dict]:
    from tqdm import tqdm

    from core.data.later_snapshots import later_snapshot_frames
    from core.fidelity.drift import truth_drift
    from core.sim.playback import playback

    rows = []
    for info in tqdm(ds.list_demos(), desc="demos"):
        demo = ds.demo(info.id)
        try:
            truth = demo.ground_truth("world_particles").astype(np.float64)
        except (FileNotFoundError, KeyError, OSError):
            continue
        start = demo.ground_truth("particles100").astype(np.float64)
        params = twin_params(ds.rope_params(info.rope_id, 0), override)
        poses = demo.poses()
        held = playback(start, parked(poses, hold_frames), params, settle_seconds=0.0)
        res = playback(start, poses, params)
        d = np.asarray(truth_drift(truth, res.particles)["mean_m"]) * 1000.0
        snaps = later_snapshot_frames(demo.path)
        first = snaps[0] if snaps and snaps[0] < len(d) else None
        rows.append(
            {
                "demo": info.id,
                "rope": info.rope_id,
                "hold_mm": hold_curve(start, held.particles, ds.fps),
                "drift_frame0_mm": round(float(d[0]), 2),
                "drift_first_macro_mm": None if first is None else round(float(d[first]), 2),
                "drift_mean_mm": round(float(d.mean()), 2),
            }
        )
    return rows


def arc_rows(params, hold_frames: int, fps: float, override: dict | None = None) -> dict:
    from core.sim.playback import playback
    from core.synth.world_rope import world_params_equal, world_playback

    pts = arc(params)
    still = np.zeros((hold_frames, 16))
    still[:, :7] = [-0.6, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0]
    still[:, 8:15] = [0.6, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0]
    still[:, [7, 15]] = 1.0
    twin = playback(pts, still, twin_params(params, override), settle_seconds=0.0)
    world = world_playback(pts, still, world_params_equal(params), settle_seconds=0.0)
    return {
        "twin_mm": hold_curve(pts, twin.particles, fps),
        "world_mm": hold_curve(pts, world.particles, fps),
    }


def _mean(rows: list[dict], key: str) -> float | None:
    v = [r[key] for r in rows if r[key] is not None]
    return round(float(np.mean(v)), 2) if v else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, required=True, help="dataset made with the VBD world")
    ap.add_argument("--hold-seconds", type=float, default=2.0, help="how long the rope rests")
    ap.add_argument("--no-arc", action="store_true", help="skip the arc on twin and world")
    ap.add_argument("--json", type=Path, help="write the rows and means here")
    ap.add_argument(
        "--twin-params",
        type=json.loads,
        default=None,
        help="JSON of RopeParams fields the twin takes instead of the catalogue's, e.g. fitted "
        "ones: '{\"friction\": 1.48}' (the world rope keeps its own)",
    )
    args = ap.parse_args()

    from core.data.store import Dataset

    ds = Dataset.open(args.dataset)
    frames = round(args.hold_seconds * ds.fps) + 1
    load0, c0, w0 = _load(), time.process_time(), time.perf_counter()
    rows = demo_rows(ds, frames, args.twin_params)
    out = {
        "twin": _commit(),
        "dataset": str(args.dataset),
        "hold_marks_s": [*HOLD_MARKS_S, args.hold_seconds],
        "twin_params": args.twin_params,
        "demos": rows,
        "mean": {
            "hold_end_mm": round(float(np.mean([r["hold_mm"][-1] for r in rows])), 2),
            "drift_frame0_mm": _mean(rows, "drift_frame0_mm"),
            "drift_first_macro_mm": _mean(rows, "drift_first_macro_mm"),
            "drift_mean_mm": _mean(rows, "drift_mean_mm"),
        },
    }
    if not args.no_arc:
        out["arc"] = arc_rows(ds.rope_params("rope_a", 0), frames, ds.fps, args.twin_params)
    out["cpu_s"] = round(time.process_time() - c0, 1)
    out["wall_s"] = round(time.perf_counter() - w0, 1)
    out["load"] = f"{load0} -> {_load()}"
    print(json.dumps(out["mean"]), json.dumps(out.get("arc")), out["cpu_s"], out["load"])
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
