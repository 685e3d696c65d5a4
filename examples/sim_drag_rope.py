"""Drag one end of a U-laid rope over its other strand; print contact margin and save the result.

.venv/bin/python examples/sim_drag_rope.py
"""

from __future__ import annotations

from core.data.rope_params import ROPE_PRESETS
from core.sim.playback import playback
from core.sim.rope import RopeSim
from core.sim.scenes import drag_end_trajectory, hairpin_layout


def main() -> None:
    params = ROPE_PRESETS["rope_b"].with_(n_particles=60)
    rope = hairpin_layout(params)  # a U: two strands 12 cm apart
    target = (rope[0, 0] + 0.1, rope[:, 1].max() + 0.12)  # beyond the other strand
    poses = drag_end_trajectory(rope, target, frames=75, lift=0.03)  # (T, 16) at 30 Hz

    # step by step, watching the capsule centrelines of the two strands
    sim = RopeSim(rope, params, "cpu")
    sim.settle(0.3)
    sim.set_grippers(poses[0])
    closest = sim.min_strand_distance()
    for frame in poses[1:]:
        sim.step(frame)
        closest = min(closest, sim.min_strand_distance())
    print(f"closest strands: {closest / params.radius:.2f} radii (2.0 = touching, no overlap)")

    # or all at once: particles (T, N, 3), gripper poses, openness and grasp flags per frame
    res = playback(rope, poses, params, device="cpu", settle_seconds=0.3)
    print(f"{len(res)} frames; end {res.particles[0, 0]} -> {res.particles[-1, 0]}")
    print(f"left gripper held the rope in {int(res.grasped[:, 0].sum())} frames")
    res.save("sim_drag_rope.npz")
    print("saved sim_drag_rope.npz")


if __name__ == "__main__":
    main()
