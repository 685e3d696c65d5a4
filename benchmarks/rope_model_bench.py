"""The twin's capsule chain (core.sim.RopeSim: XPBD contacts and grasps + the direct rod kernel)
side by side with Newton's cable (`ModelBuilder.add_rod` + `SolverVBD`, as core.synth.world_rope
builds the synthetic world) -> JSON (issue 20 item 8).

Both run the same probes (core.sim.accuracy) on rope_a: CPU seconds per simulated second on one
core (two-hand lift of a rope with a crossing), hanging stretch and sag against the catenary at
spans 0.4 / 0.6 / 0.8 L, a rope lifted by one end, the self-contact margin at the crossing under
the two-hand pull, and grasp + slip (a slack rope pulled 5 % past the rope between the grips).
The cable runs at the twin's segment count and at the world's (4x).

    taskset -c 0 python benchmarks/rope_model_bench.py --out benchmarks/results/rope_model.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_machine import describe

from core.data.rope_params import ROPE_PRESETS, RopeParams  # noqa: E402
from core.sim import accuracy  # noqa: E402


class CableFace:
    """core.synth.world_rope.WorldRope (the VBD cable) read out as the probes read a RopeSim."""

    def __init__(
        self,
        points: np.ndarray,
        params: RopeParams,
        factor: int = 1,
        bending: str = "solver",
        **kw,
    ) -> None:
        from core.synth.world_rope import WorldRope, twin_segments, world_params_equal

        wp = world_params_equal(params, bending=bending)  # factor 4: the world's own count
        segs = wp.segments if factor == 4 else twin_segments(params) * factor
        self.rope = WorldRope(points, replace(wp, segments=segs), **kw)
        self.n_seg = self.rope.n_seg
        self.radius = params.radius

    def set_grippers(self, poses16: np.ndarray) -> None:
        self.rope.set_grippers(poses16)

    def step(self, poses16: np.ndarray) -> None:
        self.rope.step(poses16)

    def particles(self) -> np.ndarray:
        return self.rope.nodes()

    def grasped_segments(self) -> list[list[int]]:
        return [list(h) for h in self.rope._held]

    def grasped_all(self) -> np.ndarray:
        return self.rope.grasped()[None]

    def segment_axes(self) -> tuple[np.ndarray, np.ndarray]:
        nodes = self.rope.nodes()
        return nodes[:-1], nodes[1:]

    def min_strand_distance(self) -> float:
        from core.sim.geometry import min_segment_distance

        a, b = self.segment_axes()
        return min_segment_distance(a, b, self.radius)


def _speed(make, params: RopeParams, frames: int, sim_kw: dict) -> float:
    from core.sim.scenes import crossing_layout, two_hand_trajectory

    pts = crossing_layout(params, 100)
    traj = two_hand_trajectory(pts, frames=frames + 2, lift=0.10)
    sim = accuracy._sim(pts, params, {**sim_kw, **({"make": make} if make else {})})
    sim.set_grippers(traj[0])
    sim.step(traj[1])
    c0 = time.process_time()
    for t in range(2, frames + 2):
        sim.step(traj[t])
        sim.particles()
    return (time.process_time() - c0) / (frames / 30.0)


def measure(name: str, make, frames: int, sim_kw: dict | None = None) -> dict:
    """Every probe for one rope model (`make` None: the twin)."""
    params = ROPE_PRESETS["rope_a"]
    kw = dict(sim_kw or {})
    if make is not None:
        kw["make"] = make
    row: dict = {"model": name}
    row["cpu_s_per_sim_s"] = min(_speed(make, params, frames, sim_kw or {}) for _ in range(2))

    def probe(what: str, fn):
        try:
            return fn()
        except RuntimeError as e:  # e.g. a grip slid off the rope's end: that is the result
            row.setdefault("failed", {})[what] = str(e)
            return None

    hangs = [
        probe(f"hang_{s}", lambda s=s: accuracy.hang(params, s, **kw)) for s in (0.4, 0.6, 0.8)
    ]
    row["hang_stretch_pct"] = [None if h is None else 100 * h["stretch"] for h in hangs]
    row["hang_sag_error_pct"] = [None if h is None else 100 * h["sag_error"] for h in hangs]
    row["lifted_stretch_pct"] = 100 * accuracy.lift(params, **kw)["stretch"]
    two = accuracy.two_hand_lift(params, **kw)
    row["crossing_margin_r"] = two["min_margin_r"]
    row["two_hand_max_stretch_pct"] = 100 * two["max_stretch"]
    pull = accuracy.pull_apart(params.with_(n_particles=40), **kw)
    row["pull_worst_stretch_pct"] = 100 * pull["worst_stretch"]
    row["pull_straight"] = pull["straight"]
    row["pull_held_and_slid"] = pull["held"] and pull["slid"]
    row["load_average_1min"] = os.getloadavg()[0]
    print(json.dumps(row), flush=True)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=150, help="timed frames (30 Hz) for the speed")
    ap.add_argument("--models", default="twin,cable,cable4", help="which models (comma list)")
    ap.add_argument("--out", default="rope_model.json", help="JSON results file")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    import warp as wp

    wp.config.quiet = True
    makers = {
        "twin": None,
        "cable": lambda pts, p, **kw: CableFace(pts, p, 1, **kw),
        "cable4": lambda pts, p, **kw: CableFace(pts, p, 4, **kw),
    }
    res = {
        "machine": describe(),
        "cpu": platform.processor() or platform.machine(),
        "affinity_cores": len(os.sched_getaffinity(0)),
        "rows": [measure(m, makers[m], args.frames) for m in args.models.split(",")],
    }
    Path(args.out).write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
