"""One rope dragged by one end, world vs twin: where the twin's own model parts from the world.

A straight rope settles in the world, a gripper takes one end, drags it 0.25 m sideways with a
3 cm lift over 3 s, lets go and waits 2 s (core.sim.scenes.drag_end_trajectory). The same is
played on the twin with the catalogue parameters and variants of them. Printed: the twin-vs-world
distance at frames of the drag and after, both ropes' mean speed there, how much each rope bends
(total turning of its tangent in the table plane) and how the world rope moves after the release
(its capsules' spin about their own axes times the radius vs their speed: rolling).

    python benchmarks/drag_scene_bench.py --bending calibrated \\
        --json benchmarks/results/drag_scene_calibrated.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_machine import describe  # noqa: E402

FRAMES = (30, 60, 80, 89, 105, 149)  # drag, just before/after release, settle
TWINS = {  # name -> factors on the catalogue parameters
    "nominal": {},
    "friction x0.1": {"friction": 0.1},
    "friction x2": {"friction": 2.0},
    "EI x5": {"bend_stiffness": 5.0},
    "damping x0.2": {"damping": 0.2},
}


def turning(points: np.ndarray) -> float:
    """Total turning [rad] of a rope's tangent in the table plane: how much it is bent."""
    t = np.diff(points[:, :2], axis=0)
    return float(np.abs(np.diff(np.unwrap(np.arctan2(t[:, 1], t[:, 0])))).sum())


def world_run(rope: str, bending: str):
    """The drag scene in the world, and how its rope moves at the end (spin vs speed)."""
    from core.data.rope_params import ROPE_PRESETS
    from core.sim import quat as Q
    from core.synth.world import drag_end_scene

    nominal = ROPE_PRESETS[rope]
    scene = drag_end_scene(nominal, bending)
    sim = scene.sim
    q = sim.state_0.body_q.numpy()[sim.rope_bodies].astype(np.float64)
    qd = sim.state_0.body_qd.numpy()[sim.rope_bodies].astype(np.float64)
    axis = Q.rotate(q[:, 3:7], np.array([0.0, 0.0, 1.0]))
    roll = {
        "speed_mm_s": 1e3 * float(np.linalg.norm(qd[:, :3], axis=1).mean()),
        "spin_rad_s": float(np.abs((qd[:, 3:6] * axis).sum(axis=1)).mean()),
        "radius_m": nominal.radius,
    }
    return nominal, scene.start, scene.poses, scene.nodes, roll


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--rope", default="rope_a", help="catalogue rope")
    ap.add_argument("--bending", choices=["solver", "calibrated"], default="calibrated")
    ap.add_argument("--json", type=Path, help="write the numbers here")
    args = ap.parse_args()
    from core.fidelity.drift import truth_drift
    from core.fidelity.rope_distance import resample_trajectory
    from core.sim.playback import batch_playback

    nominal, start, traj, world, roll = world_run(args.rope, args.bending)
    w100 = resample_trajectory(world, 100)
    params = [
        nominal.with_(**{k: getattr(nominal, k) * f for k, f in v.items()}) for v in TWINS.values()
    ]
    twins = batch_playback([start] * len(params), [traj] * len(params), params, device="cpu")
    speed = lambda p: 30e3 * np.linalg.norm(np.diff(p, axis=0), axis=-1).mean(axis=1)  # noqa: E731
    out = {"machine": describe(), "rope": args.rope, "bending": args.bending, "frames": FRAMES}
    out["world"] = {
        "speed_mm_s": [float(speed(w100)[f - 1]) for f in FRAMES],
        "turning_rad": [turning(w100[f]) for f in FRAMES],
        "after": roll,
    }
    out["twins"] = {}
    for name, res in zip(TWINS, twins, strict=True):
        d = truth_drift(world, res.particles)["mean_m"]
        out["twins"][name] = {
            "drift_mm": [1e3 * d[f] for f in FRAMES],
            "speed_mm_s": [float(speed(res.particles)[f - 1]) for f in FRAMES],
            "turning_rad": [turning(res.particles[f]) for f in FRAMES],
        }
    print(f"{args.rope}, {args.bending} world; frames {FRAMES} (release at 80)")
    print(f"world speed mm/s {np.round(out['world']['speed_mm_s'], 1).tolist()}")
    print(f"world turning rad {np.round(out['world']['turning_rad'], 2).tolist()}")
    print(
        f"world at the end: speed {roll['speed_mm_s']:.1f} mm/s, spin x radius "
        f"{1e3 * roll['spin_rad_s'] * roll['radius_m']:.1f} mm/s ({roll['spin_rad_s']:.2f} rad/s)"
    )
    for name, t in out["twins"].items():
        drift, fast = np.round(t["drift_mm"], 1).tolist(), np.round(t["speed_mm_s"], 1).tolist()
        bent = np.round(t["turning_rad"], 2).tolist()
        print(f"{name:<14} drift mm {drift}  speed mm/s {fast}  turning {bent}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
