"""Rope-twin benchmarks: CPU speed, accuracy/speed trade-off, GPU batch throughput -> JSON.

python benchmarks/sim_bench.py --cpu --tradeoff --out sim_cpu.json      (taskset -c 0 for 1 core)
python benchmarks/sim_bench.py --gpu --worlds 1,64,1024 --out sim_gpu.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.data.rope_params import ROPE_PRESETS  # noqa: E402
from core.sim.model import DEFAULT_CHAIN_SWEEPS, DEFAULT_ITERATIONS, DEFAULT_SUBSTEPS  # noqa: E402

CHOSEN = {
    "substeps": DEFAULT_SUBSTEPS,
    "iterations": DEFAULT_ITERATIONS,
    "chain_sweeps": DEFAULT_CHAIN_SWEEPS,
}
CHEAPER = {"substeps": 10, "iterations": 2, "chain_sweeps": 4}
DEARER = {"substeps": 40, "iterations": 4, "chain_sweeps": 8}


def _setting(s: str) -> dict:
    sub, it, sw = (int(v) for v in s.split("x"))
    return {"substeps": sub, "iterations": it, "chain_sweeps": sw}


def _scene(n: int = 100):
    from core.sim.scenes import crossing_layout, two_hand_trajectory

    params = ROPE_PRESETS["rope_a"]
    pts = crossing_layout(params, n)
    return params, pts, two_hand_trajectory(pts, frames=400, lift=0.10)


def bench_cpu(frames: int, setting: dict) -> dict:
    """Wall seconds per simulated second, one 100-particle rope, self-contact, two grippers."""
    from core.sim.rope import RopeSim

    params, pts, traj = _scene()
    t0 = time.perf_counter()
    sim = RopeSim(pts, params, "cpu", **setting)
    build = time.perf_counter() - t0
    sim.set_grippers(traj[0])
    sim.step(traj[1])
    t0, c0 = time.perf_counter(), time.process_time()
    for t in range(2, 2 + frames):
        sim.step(traj[t % len(traj)])
        sim.particles()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "setting": setting,
        "segments": sim.n_seg,
        "frames": frames,
        "build_and_capture_s": build,
        "wall_s_per_sim_s": wall / (frames / 30.0),
        "cpu_s_per_sim_s": cpu / (frames / 30.0),
        "load_average_1min": os.getloadavg()[0],
        "grasped": sim.grasped_all()[0].tolist(),
    }


def _accuracy_run(setting: dict, frames: int = 120) -> dict:
    """Two-gripper lift of a rope with a crossing: worst stretch and self-contact margin."""
    from core.sim.rope import RopeSim
    from core.sim.scenes import crossing_layout, two_hand_trajectory

    params = ROPE_PRESETS["rope_a"]
    pts = crossing_layout(params, 100)
    traj = two_hand_trajectory(pts, frames=frames, lift=0.12)
    sim = RopeSim(pts, params, "cpu", **setting)
    sim.set_grippers(traj[0])
    stretch, margin = 0.0, np.inf
    wall = cpu = 0.0
    for t in range(1, frames):
        t0, c0 = time.perf_counter(), time.process_time()
        sim.step(traj[t])
        p = sim.particles().astype(np.float64)
        wall += time.perf_counter() - t0
        cpu += time.process_time() - c0
        length = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        stretch = max(stretch, abs(length / params.length - 1.0))
        margin = min(margin, sim.min_strand_distance() / params.radius)
    return {
        "setting": setting,
        "max_stretch_pct": 100 * stretch,
        "min_self_distance_over_radius": margin,
        "wall_s_per_sim_s": wall / ((frames - 1) / 30.0),
        "cpu_s_per_sim_s": cpu / ((frames - 1) / 30.0),
        "finite": bool(np.all(np.isfinite(sim.particles()))),
    }


def bench_gpu(
    worlds: list[int], frames: int, settings: list[dict], device: str = "cuda"
) -> list[dict]:
    """Aggregate simulated rope-seconds per wall second for W ropes in parallel worlds."""
    import warp as wp

    from core.sim.rope import RopeSim

    params, pts, traj = _scene()
    out = []
    for setting in settings:
        for w in worlds:
            t0 = time.perf_counter()
            sim = RopeSim(pts, params, device, n_worlds=w, **setting)
            build = time.perf_counter() - t0
            sim.set_grippers(traj[0])
            sim.step(traj[1])
            for t in range(2, 5):
                sim.step(traj[t])
            wp.synchronize()
            t0 = time.perf_counter()
            for t in range(5, 5 + frames):
                sim.step(traj[t % len(traj)])
            wp.synchronize()
            wall = time.perf_counter() - t0
            p = sim.particles_all()
            row = {
                "setting": setting,
                "worlds": w,
                "frames": frames,
                "build_and_capture_s": build,
                "wall_s": wall,
                "rope_seconds_per_wall_second": w * frames / 30.0 / wall,
                "wall_s_per_sim_s_per_rope_batch": wall / (frames / 30.0),
                "all_grasped": bool(sim.grasped_all().all()),
                "finite": bool(np.isfinite(p).all()),
            }
            print(json.dumps(row), flush=True)
            out.append(row)
            del sim
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cpu", action="store_true", help="CPU wall s per simulated s (cold + warm)")
    ap.add_argument("--tradeoff", action="store_true", help="stretch / contact margin vs settings")
    ap.add_argument("--gpu", action="store_true", help="GPU batch throughput (needs CUDA)")
    ap.add_argument("--device", default="cuda", help="device for --gpu (cpu only to try it)")
    ap.add_argument("--worlds", default="1,64,1024", help="world counts for --gpu")
    ap.add_argument("--frames", type=int, default=90, help="timed frames (30 Hz)")
    ap.add_argument(
        "--settings",
        default="",
        help="comma list SUBSTEPSxITERATIONSxSWEEPS for --gpu/--tradeoff (default: chosen, "
        "cheaper, dearer)",
    )
    ap.add_argument("--out", default="sim_bench.json", help="JSON results file")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    settings = [_setting(s) for s in args.settings.split(",") if s] or [CHOSEN, CHEAPER, DEARER]
    res: dict = {
        "machine": platform.node(),
        "cpu": platform.processor() or platform.machine(),
        "affinity_cores": len(os.sched_getaffinity(0)),
        "python": platform.python_version(),
    }
    if args.cpu:
        t0 = time.perf_counter()
        res["cpu_first"] = bench_cpu(args.frames, CHOSEN)  # includes kernel load/compile
        res["cpu_first"]["process_total_s"] = time.perf_counter() - t0
        res["cpu_warm"] = bench_cpu(args.frames, CHOSEN)
        print(json.dumps({"cpu_warm": res["cpu_warm"]}), flush=True)
    if args.tradeoff:
        res["tradeoff"] = [_accuracy_run(s) for s in settings]
        for r in res["tradeoff"]:
            print(json.dumps(r), flush=True)
    if args.gpu:
        res["gpu_name"] = wp.get_device(args.device).name
        worlds = [int(w) for w in args.worlds.split(",")]
        res["gpu"] = bench_gpu(worlds, args.frames, settings, args.device)
    Path(args.out).write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
