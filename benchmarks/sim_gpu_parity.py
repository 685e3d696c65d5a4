"""batch_playback on a GPU against the same ropes on the CPU: agreement, stretch, contact -> JSON.

python benchmarks/sim_gpu_parity.py --ropes 16 --frames 150 --out sim_gpu_parity.json

XPBD on a GPU runs its constraint sums in a different order, so the two devices are not
bit-identical; this reports how far they drift apart and whether each stays physical.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_machine import describe

from core.data.rope_params import ROPE_PRESETS  # noqa: E402
from core.sim.geometry import min_self_distance  # noqa: E402
from core.sim.playback import batch_playback  # noqa: E402
from core.sim.scenes import crossing_layout, two_hand_trajectory  # noqa: E402


def scenes(k: int, frames: int):
    """k ropes over the four presets, each with its own lift, pulled by both hands."""
    names = sorted(ROPE_PRESETS)
    params, starts, trajs = [], [], []
    for i in range(k):
        p = ROPE_PRESETS[names[i % len(names)]]
        pts = crossing_layout(p, 100, loop=0.30 + 0.02 * (i % 5))
        params.append(p)
        starts.append(pts)
        trajs.append(two_hand_trajectory(pts, frames=frames, lift=0.06 + 0.01 * (i % 6)))
    return params, starts, trajs


def rope_stats(particles: np.ndarray, p) -> dict:
    seg = np.linalg.norm(np.diff(particles, axis=1), axis=-1).sum(axis=1)
    return {
        "max_stretch_pct": float(np.abs(seg / p.length - 1).max() * 100),
        "min_strand_gap_r": float(
            min(min_self_distance(f, p.radius) for f in particles[::5]) / p.radius
        ),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--ropes", type=int, default=16, help="ropes played at once (one world each)")
    ap.add_argument("--frames", type=int, default=150, help="frames per trajectory (30 Hz)")
    ap.add_argument("--device", default="cuda", help="device compared with the CPU")
    ap.add_argument("--out", default="sim_gpu_parity.json", help="JSON results file")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    import warp as wp

    wp.config.quiet = True
    params, starts, trajs = scenes(args.ropes, args.frames)
    runs = {}
    for device in (args.device, "cpu"):
        t0 = time.perf_counter()
        res = batch_playback(starts, trajs, params, device=device)
        runs[device] = (res, time.perf_counter() - t0)
        print(f"{device}: {runs[device][1]:.1f} s", flush=True)
    gpu, cpu = runs[args.device][0], runs["cpu"][0]
    ropes = []
    for i, p in enumerate(params):
        d = np.linalg.norm(gpu[i].particles - cpu[i].particles, axis=-1)
        ropes.append(
            {
                "preset": p.name,
                "gpu": rope_stats(gpu[i].particles, p),
                "cpu": rope_stats(cpu[i].particles, p),
                "max_gpu_cpu_mm": float(d.max() * 1000),
                "mean_gpu_cpu_mm": float(d.mean() * 1000),
                "grasp_states_equal": bool((gpu[i].grasped == cpu[i].grasped).all()),
            }
        )
        print(json.dumps(ropes[-1]), flush=True)
    out = {
        "machine": describe(),
        "gpu_name": wp.get_device(args.device).name,
        "ropes": args.ropes,
        "frames": args.frames,
        "gpu_wall_s": runs[args.device][1],
        "cpu_wall_s": runs["cpu"][1],
        "per_rope": ropes,
    }
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
