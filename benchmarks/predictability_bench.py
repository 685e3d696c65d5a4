"""How predictable is a demo at all? The drift floor no twin can beat -> JSON + table.

Each demo is replayed twice on the same model from the same start, once with every start point
moved by `--noise` (default 0.1 mm, well below what any perception sees; in the table plane,
so the rope stays on the table): the distance between the two runs at the end of the first
macro action (the demo's first later snapshot) is how far the model's own chaos carries a
difference that small. Done for the world (the VBD cable, from its stored frame-0 rope, with
its hidden parameters) and for the twin (nominal parameters, from the true start). Issue 13's
target (fitted twin within 5 mm of the world there) is only meaningful above the world's floor.

    taskset -c 0 python benchmarks/predictability_bench.py --dataset sessions/paper_fidelity \\
        --demos synth_0066,synth_0072,synth_0078 --json benchmarks/results/predictability.json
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

from bench_machine import describe  # noqa: E402


def apart_mm(a: np.ndarray, b: np.ndarray, frame: int) -> float:
    """Mean distance between two runs' ropes at `frame` (the first run resampled as truth)."""
    from core.fidelity.drift import truth_drift

    return 1000.0 * float(truth_drift(a[: frame + 1], b[: frame + 1])["mean_m"][frame])


def demo_row(demo, rope_params, noise: float) -> dict | None:
    from core.data.later_snapshots import later_snapshot_frames
    from core.fidelity.sysid import nudged
    from core.sim.playback import playback
    from core.synth.world_rope import WorldRopeParams, world_playback

    snaps = later_snapshot_frames(demo.path)
    if not snaps:
        return None
    frame = snaps[0]
    poses = demo.poses()[: frame + 1]
    world0 = demo.ground_truth("world_particles")[0].astype(np.float64)
    wp = WorldRopeParams.from_dict(demo.ground_truth("world_rope"))
    c0 = time.process_time()
    w_a = world_playback(world0, poses, wp, settle_seconds=0.0).particles
    w_b = world_playback(nudged(world0, noise, 1), poses, wp, settle_seconds=0.0).particles
    world_cpu = time.process_time() - c0
    start = demo.ground_truth("particles100").astype(np.float64)
    t_a = playback(start, poses, rope_params).particles
    t_b = playback(nudged(start, noise, 2), poses, rope_params).particles
    return {
        "demo": demo.path.name,
        "first_macro_frame": int(frame),
        "world_vs_world_mm": round(apart_mm(w_a, w_b, frame), 2),
        "twin_vs_twin_mm": round(apart_mm(t_a, t_b, frame), 2),
        "world_cpu_s": round(world_cpu, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dataset", type=Path, required=True, help="dataset made with the VBD world")
    ap.add_argument("--demos", default="", help="comma list of demo ids (default: all)")
    ap.add_argument("--noise", type=float, default=1e-4, help="start nudge per point [m]")
    ap.add_argument("--json", type=Path, help="write the rows here")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    import warp as wp

    wp.config.quiet = True
    from tqdm import tqdm

    from core.data.store import Dataset

    ds = Dataset.open(args.dataset)
    ids = [d for d in args.demos.split(",") if d] or [i.id for i in ds.list_demos()]
    rows = []
    for demo_id in tqdm(ids, desc="demos"):
        info = next(i for i in ds.list_demos() if i.id == demo_id)
        row = demo_row(ds.demo(demo_id), ds.rope_params(info.rope_id, 0), args.noise)
        if row is not None:
            print(json.dumps(row), flush=True)
            rows.append(row)
    print(f"\n| demo | world vs world | twin vs twin |  (start nudged {1000 * args.noise} mm)")
    print("|---|---|---|")
    for r in rows:
        print(f"| {r['demo']} | {r['world_vs_world_mm']} mm | {r['twin_vs_twin_mm']} mm |")
    if args.json:
        out = {"machine": describe(), "noise_m": args.noise, "rows": rows}
        args.json.write_text(json.dumps(out, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
