"""The self-contained sim demo: a rope with one crossing, one gripper drags an end across it.

`run_demo` plays the scene and measures the rope-twin checks (contact, length, grasp, release,
topology kept while settling); the CLI draws it into a Rerun recording and prints the table.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from core.data.conventions import FPS
from core.data.rope_params import ROPE_PRESETS, RopeParams
from core.sim.geometry import crossings
from core.sim.rope import RopeSim
from core.sim.scenes import crossing_layout, drag_end_trajectory


@dataclass
class Check:
    """One pass/fail line of the demo table."""

    name: str
    value: float
    limit: str
    passed: bool


@dataclass
class DemoResult:
    """Frames of the demo (particles, gripper commands, grasp flags) and its checks."""

    params: RopeParams
    particles: np.ndarray  # (T, N, 3)
    poses: np.ndarray  # (T, 16)
    grasped: np.ndarray  # (T, 2)
    checks: list[Check] = field(default_factory=list)
    wall_s_per_sim_s: float = 0.0


def run_demo(seconds: float = 3.0, params: RopeParams | None = None, n: int = 100) -> DemoResult:
    """Build, settle, drag the left end over the loop for `seconds`, release, let it rest."""
    params = params or ROPE_PRESETS["rope_a"]
    pts0 = crossing_layout(params, n, loop=0.5)
    before = crossings(pts0)
    sim = RopeSim(pts0, params, "cpu")
    settled = sim.settle(0.5)
    after = crossings(settled)
    frames = max(20, int(round(seconds * FPS)))
    # carry the left end over the loop to the far side of the rope
    target = (float(np.median(settled[:, 0])) + 0.05, float(settled[:, 1].max()) + 0.10)
    traj = drag_end_trajectory(settled, target, frames=frames, lift=0.03)
    rest = np.repeat(traj[-1:], int(FPS), axis=0)  # one more second open, rope at rest
    traj = np.concatenate([traj, rest])
    sim.set_grippers(traj[0])
    out_p = [settled]
    grasped = [sim.grasped_all()[0]]
    follow, closest, stretch = 0.0, np.inf, 0.0
    wall = 0.0
    for t in range(1, len(traj)):
        t0 = time.perf_counter()
        sim.step(traj[t])
        p = sim.particles().astype(np.float64)
        wall += time.perf_counter() - t0
        g = sim.grasped_all()[0]
        if g[0]:
            follow = max(follow, float(np.linalg.norm(p[0] - traj[t, :3])))
        closest = min(closest, sim.min_strand_distance())
        stretch = max(
            stretch, abs(np.linalg.norm(np.diff(p, axis=0), axis=1).sum() / params.length - 1)
        )
        out_p.append(p)
        grasped.append(g)
    final = out_p[-1]
    was_grasped = bool(np.any(np.array(grasped)[:, 0]))
    same_topology = len(before) == len(after) and all(
        b[2] == a[2] for b, a in zip(before, after, strict=False)
    )
    checks = [
        Check(
            "settle keeps the crossing(s)",
            float(len(after)),
            f"{len(before)}, same on top",
            same_topology and len(after) >= 1,
        ),
        Check("gripper grasped the end", float(was_grasped), "1", was_grasped),
        Check(
            "grasped end follows gripper (mm)", 1000 * follow, "< 5", was_grasped and follow < 0.005
        ),
        Check(
            "min strand distance (radii)",
            closest / params.radius,
            ">= 1.9",
            closest >= 1.9 * params.radius,
        ),
        Check("max length change (%)", 100 * stretch, "< 1.5", stretch < 0.015),
        Check(
            "rope back on table after release (mm)",
            1000 * float(final[:, 2].max()),
            f"< {4000 * params.radius:.0f}",
            float(final[:, 2].max()) < 4 * params.radius,
        ),
        Check(
            "dragged end ended across the rope",
            float(final[0, 1]),
            f"> {settled[:, 1].max():.3f}",
            bool(final[0, 1] > settled[:, 1].max()),
        ),
    ]
    return DemoResult(
        params=params,
        particles=np.array(out_p, dtype=np.float32),
        poses=traj,
        grasped=np.array(grasped),
        checks=checks,
        wall_s_per_sim_s=wall / ((len(traj) - 1) / FPS),
    )
