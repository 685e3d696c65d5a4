"""Outputs and speed of core routines across a rewrite (issue 20 item 6): the same inputs run
through two code trees, compared. Covers the perception voxel fusion (np.add.at ->
bincount/reduceat), teleop quaternion sign flips (loop -> cumsum), the skeleton colour ramp
(hand-coded -> matplotlib's viridis) and the four segment-intersection routines (-> one in
core.data.polyline).

    PYTHONPATH=OLD .venv/bin/python benchmarks/core_parity.py --save old.npz
    PYTHONPATH=NEW .venv/bin/python benchmarks/core_parity.py --compare old.npz
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np


def _inputs() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    walks = [np.cumsum(rng.normal(0, 0.02, (m, 3)), axis=0) for m in (40, 100, 150, 400)]
    return {
        "points": rng.normal(0, 0.05, (200_000, 3)),
        "colours": rng.uniform(0, 1, (200_000, 3)),
        "footprints": rng.uniform(1e-4, 2e-3, 200_000),
        "quats": rng.normal(size=(20_000, 4)),
        "s": np.linspace(-0.1, 1.1, 1001),
        **{f"walk{i}": w for i, w in enumerate(walks)},
    }


def _time(fn, repeats: int = 5) -> float:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def run() -> tuple[dict[str, np.ndarray], dict[str, float]]:
    from core.annotate.colours import arclength_colours
    from core.data.teleop import sign_consistent
    from core.perception.fusion import voxel_downsample
    from core.perception.ordering import refine_crossing
    from core.policy.rollout import count_crossings
    from core.sim.geometry import crossings
    from core.synth.knots import _segment_intersections

    x = _inputs()
    out: dict[str, np.ndarray] = {}
    P, C, F = voxel_downsample(x["points"], x["colours"], x["footprints"], 0.0015)
    out.update(voxel_P=P, voxel_C=C, voxel_F=F)
    out["signs"] = sign_consistent(x["quats"])
    out["colours"] = arclength_colours(x["s"])
    for i in range(4):
        w = x[f"walk{i}"]
        out[f"sim_crossings{i}"] = np.array(crossings(w), dtype=np.float64).reshape(-1, 3)
        out[f"knot_hits{i}"] = np.array(_segment_intersections(w[:, :2])).reshape(-1, 4)
        out[f"count{i}"] = np.array([count_crossings(w)])
        n = len(w)
        out[f"refine{i}"] = np.array(
            [
                refine_crossing(w[:, :2], a, b, 6)
                for a in range(5, n - 5, 7)
                for b in (n // 3, n - 8)
            ]
        )
    times = {
        "voxel_downsample 200k points (s)": _time(
            lambda: voxel_downsample(x["points"], x["colours"], x["footprints"], 0.0015)
        ),
        "sign_consistent 20k quaternions (s)": _time(lambda: sign_consistent(x["quats"])),
        "knot _segment_intersections, 400 points (s)": _time(
            lambda: _segment_intersections(x["walk3"][:, :2])
        ),
        "sim crossings, 400 points (s)": _time(lambda: crossings(x["walk3"])),
        "count_crossings, 400 points (s)": _time(lambda: count_crossings(x["walk3"])),
    }
    return out, times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--save", type=Path, help="store outputs and timings here (.npz)")
    ap.add_argument("--compare", type=Path, help="compare with outputs stored by --save")
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/core_parity.json"))
    args = ap.parse_args()
    out, times = run()
    print(f"machine: {platform.node()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")
    if args.save:
        np.savez(args.save, **out, times=json.dumps(times))
    if args.compare:
        ref = np.load(args.compare)
        old_times = json.loads(str(ref["times"]))
        report: dict = {"outputs": {}, "seconds": {}, "load": os.getloadavg()[0]}
        for k, v in out.items():
            a = ref[k]
            same = a.shape == v.shape and np.array_equal(a, v)
            diff = float(np.abs(a.astype(float) - v).max()) if a.shape == v.shape and a.size else 0
            report["outputs"][k] = {"bit_identical": same, "max_abs_diff": diff}
            print(f"{k}: shape {v.shape}, identical {same}, max diff {diff:.3g}")
        for k, t in times.items():
            report["seconds"][k] = {"before": old_times[k], "after": t}
            print(f"{k}: before {old_times[k]:.4f}, after {t:.4f}")
        args.json.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
