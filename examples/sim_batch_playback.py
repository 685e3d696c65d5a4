"""Replay many ropes at once, one Newton world each (a GPU for many): each of the four rope
presets laid with a crossing, both ends lifted; print each rope's stretch and closest strands.

.venv/bin/python examples/sim_batch_playback.py [--ropes 8] [--device cpu|cuda]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from core.data.rope_params import ROPE_PRESETS
from core.sim.geometry import min_self_distance
from core.sim.playback import batch_playback
from core.sim.scenes import crossing_layout, two_hand_trajectory


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ropes", type=int, default=8, help="ropes played together")
    ap.add_argument("--device", default="cpu", help="cpu, or cuda for many ropes")
    ap.add_argument("--frames", type=int, default=90, help="frames per trajectory (30 Hz)")
    args = ap.parse_args()

    names = sorted(ROPE_PRESETS)
    params = [ROPE_PRESETS[names[i % len(names)]] for i in range(args.ropes)]
    starts = [crossing_layout(p, 100) for p in params]
    trajs = [
        two_hand_trajectory(s, frames=args.frames, lift=0.05 + 0.01 * (i % 6))
        for i, s in enumerate(starts)
    ]
    t0 = time.perf_counter()
    results = batch_playback(starts, trajs, params, device=args.device)
    wall = time.perf_counter() - t0
    for p, r in zip(params, results, strict=True):
        length = np.linalg.norm(np.diff(r.particles, axis=1), axis=-1).sum(axis=1)
        gap = min(min_self_distance(f, p.radius) for f in r.particles[::10]) / p.radius
        print(
            f"{p.name}: stretch {100 * np.abs(length / p.length - 1).max():.2f} %, "
            f"closest strands {gap:.2f} radii, grasped at the end {r.grasped[-1].tolist()}"
        )
    sim_s = args.ropes * args.frames / 30.0
    print(
        f"{args.ropes} ropes x {args.frames} frames on {args.device}: {wall:.1f} s wall "
        f"({sim_s / wall:.1f} rope-seconds per second, settling and build included)"
    )


if __name__ == "__main__":
    main()
