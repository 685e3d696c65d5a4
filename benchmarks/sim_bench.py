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

from bench_machine import describe  # noqa: E402

from core.data.rope_params import ROPE_PRESETS  # noqa: E402
from core.sim.model import (  # noqa: E402
    DEFAULT_COLLIDE_EVERY,
    DEFAULT_ITERATIONS,
    DEFAULT_ROD_PASSES,
    DEFAULT_SUBSTEPS,
)

CHOSEN = {
    "substeps": DEFAULT_SUBSTEPS,
    "iterations": DEFAULT_ITERATIONS,
    "rod_passes": DEFAULT_ROD_PASSES,
    "collide_every": DEFAULT_COLLIDE_EVERY,
}
PREVIOUS = {"substeps": 10, "iterations": 2, "rod_passes": 1, "segments": 53}  # 3-radius capsules
CHEAPER = {"substeps": 4, "iterations": 2, "rod_passes": 2}
DEARER = {"substeps": 10, "iterations": 2, "rod_passes": 2, "segments": 53}


def _setting(s: str) -> dict:
    """SUBSTEPSxITERATIONSxRODPASSES[xSEGMENTS[xCOLLIDE_EVERY]] (segments 0: the default)."""
    v = [int(x) for x in s.split("x")]
    out = {"substeps": v[0], "iterations": v[1], "rod_passes": v[2]}
    if len(v) > 3 and v[3]:
        out["segments"] = v[3]
    if len(v) > 4:
        out["collide_every"] = v[4]
    return out


def _scene(n: int = 100):
    from core.sim.scenes import crossing_layout, two_hand_trajectory

    params = ROPE_PRESETS["rope_a"]
    pts = crossing_layout(params, n)
    return params, pts, two_hand_trajectory(pts, frames=400, lift=0.10)


def bench_cpu(frames: int, setting: dict) -> dict:
    """Seconds per simulated second (wall and this process's CPU), one 100-particle rope,
    self-contact, two grippers."""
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


def _accuracy_run(setting: dict, frames: int) -> dict:
    """Speed and the accuracy probes of core.sim.accuracy for one setting (rope_a, 100 points):
    hanging stretch and sag vs the catenary at spans 0.4 / 0.6 / 0.8 L, a rope lifted by one
    end, a two-hand lift of a rope with a crossing (worst stretch, self-contact margin)."""
    from core.sim import accuracy

    params = ROPE_PRESETS["rope_a"]
    speed = min((bench_cpu(frames, setting) for _ in range(2)), key=lambda r: r["cpu_s_per_sim_s"])
    hangs = [accuracy.hang(params, s, **setting) for s in (0.4, 0.6, 0.8)]
    lifted = accuracy.lift(params, **setting)
    two = accuracy.two_hand_lift(params, **setting)
    return {
        "setting": setting,
        "segments": speed["segments"],
        "cpu_s_per_sim_s": speed["cpu_s_per_sim_s"],
        "wall_s_per_sim_s": speed["wall_s_per_sim_s"],
        "hang_stretch_pct": [100 * h["stretch"] for h in hangs],
        "hang_sag_error_pct": [100 * h["sag_error"] for h in hangs],
        "lifted_stretch_pct": 100 * lifted["stretch"],
        "two_hand_max_stretch_pct": 100 * two["max_stretch"],
        "min_self_distance_over_radius": two["min_margin_r"],
        "finite": two["finite"],
        "load_average_1min": os.getloadavg()[0],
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
        help="comma list SUBSTEPSxITERATIONSxRODPASSES[xSEGMENTS[xCOLLIDE_EVERY]] for "
        "--gpu/--tradeoff (default: chosen, previous, cheaper, dearer)",
    )
    ap.add_argument("--out", default="sim_bench.json", help="JSON results file")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    settings = [_setting(s) for s in args.settings.split(",") if s] or [
        CHOSEN,
        PREVIOUS,
        CHEAPER,
        DEARER,
    ]
    res: dict = {
        "machine": describe(),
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
        res["tradeoff"] = []
        for s in settings:
            res["tradeoff"].append(_accuracy_run(s, args.frames))
            print(json.dumps(res["tradeoff"][-1]), flush=True)
    if args.gpu:
        res["gpu_name"] = wp.get_device(args.device).name
        worlds = [int(w) for w in args.worlds.split(",")]
        res["gpu"] = bench_gpu(worlds, args.frames, settings, args.device)
    Path(args.out).write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
