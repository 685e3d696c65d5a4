"""Playback parity across a change of the twin's maths: the same scenes played back by two code
trees, compared frame by frame (issue 20 item 4 moved core/sim's quaternions to scipy).

    # with the old tree first on the path, then the new one:
    PYTHONPATH=OLD .venv/bin/python benchmarks/sim_quat_parity.py --save old.npz
    PYTHONPATH=NEW .venv/bin/python benchmarks/sim_quat_parity.py --compare old.npz

Scenes exercise every quaternion path: capsule frames of a curved layout, grasp offsets under
yawed and tilted grippers, slips along the rope, and the settle.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation


def scenes() -> dict[str, tuple[np.ndarray, np.ndarray, object]]:
    from core.data.rope_params import ROPE_PRESETS
    from core.sim.scenes import crossing_layout, drag_end_trajectory, two_hand_trajectory

    params = ROPE_PRESETS["rope_a"].with_(n_particles=60)
    cross = crossing_layout(params)
    out = {}
    pull = two_hand_trajectory(cross, frames=60, spread=0.4)
    T = len(pull)
    for arm, sign in ((0, 1.0), (1, -1.0)):  # yaw and tilt the grippers as they go
        turn = Rotation.from_euler(
            "zx", np.stack([sign * np.linspace(0, 1.2, T), np.linspace(0, 0.3, T)], 1)
        )
        pull[:, 8 * arm + 3 : 8 * arm + 7] = (
            turn * Rotation.from_quat(pull[:, 8 * arm + 3 : 8 * arm + 7])
        ).as_quat()
    out["crossing_two_hands_yawed"] = (cross, pull, params)
    out["crossing_drag_end"] = (cross, drag_end_trajectory(cross, np.array([0.1, 0.3]), 45), params)
    return out


def run(ulp: bool = False) -> dict[str, np.ndarray]:
    """Each scene's particles and grasp flags; with `ulp` the start particles are moved by one
    float32 ulp first (the twin's own sensitivity, the scale any change of its maths meets)."""
    import warp as wp

    from core.sim.playback import playback

    wp.config.quiet = True
    res = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, (p0, poses, params) in scenes().items():
            if ulp:
                p0 = np.nextafter(p0.astype(np.float32), np.float32(np.inf)).astype(np.float64)
            r = playback(p0, poses, params, device="cpu", settle_seconds=0.3)
            res[name] = r.particles
            res[name + "_grasped"] = r.grasped
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--save", type=Path, help="play the scenes and store their particles here")
    ap.add_argument("--compare", type=Path, help="play the scenes and compare with this file")
    ap.add_argument("--ulp", action="store_true", help="move the start particles by one ulp")
    ap.add_argument("--json", type=Path, default=Path("benchmarks/results/sim_quat_parity.json"))
    args = ap.parse_args()
    res = run(args.ulp)
    if args.save:
        np.savez(args.save, **res)
    if args.compare:
        ref = np.load(args.compare)
        report = {}
        for k in res:
            a, b = np.asarray(ref[k]), np.asarray(res[k])
            diff = float(np.abs(a.astype(np.float64) - b).max()) if a.shape == b.shape else None
            report[k] = {
                "shape": list(b.shape),
                "max_abs_diff": diff,
                "bit_identical": bool(a.shape == b.shape and np.array_equal(a, b)),
            }
            print(k, report[k])
        args.json.write_text(json.dumps(report, indent=2) + "\n")


if __name__ == "__main__":
    main()
