"""Ready-made rope layouts and scripted gripper trajectories (demo, tests, benchmarks, examples)."""

from __future__ import annotations

import numpy as np

from core.data.polyline import cumulative_arc_length
from core.data.rope_params import RopeParams
from core.sim.geometry import prepare_initial

TOP_DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # xyzw: gripper +z pointing down at the table
PARK_LEFT = np.array([-0.6, -0.3, 0.4])
PARK_RIGHT = np.array([0.6, -0.3, 0.4])


def straight_layout(params: RopeParams, n: int | None = None, y: float = 0.0) -> np.ndarray:
    """Rope lying straight along x, centred at the origin, on the table."""
    n = params.n_particles if n is None else n
    x = np.linspace(-params.length / 2, params.length / 2, n)
    return np.stack([x, np.full(n, y), np.full(n, params.radius)], axis=1)


def hairpin_layout(params: RopeParams, n: int | None = None, gap: float = 0.12) -> np.ndarray:
    """Rope laid as a U: two parallel strands `gap` apart joined by a half circle at +x."""
    n = params.n_particles if n is None else n
    r = gap / 2
    straight = (params.length - np.pi * r) / 2
    if straight <= 0:
        raise ValueError("rope too short for this hairpin gap")
    x0 = -straight / 2
    lower = np.stack([np.linspace(x0, x0 + straight, 200), np.full(200, -r)], 1)
    ang = np.linspace(-np.pi / 2, np.pi / 2, 200)
    turn = np.stack([x0 + straight + r * np.cos(ang), r * np.sin(ang)], 1)
    upper = np.stack([np.linspace(x0 + straight, x0, 200), np.full(200, r)], 1)
    xy = np.concatenate([lower, turn[1:], upper[1:]])
    pts = np.concatenate([xy, np.full((len(xy), 1), params.radius)], axis=1)
    return prepare_initial(pts, params, n)


def crossing_layout(params: RopeParams, n: int | None = None, loop: float = 0.35) -> np.ndarray:
    """Rope on the table with one loop and one crossing (a prolate cycloid arc).

    `loop` is the loop diameter as a fraction of ... the rope length's share used by the loop.
    The strand that is later along the rope is lifted over the earlier one.
    """
    n = params.n_particles if n is None else n
    u = np.linspace(0.0, 1.0, 2000)
    rho = 1.0
    advance = 2.0 * np.pi * rho * 0.45
    x = advance * u + rho * np.sin(2 * np.pi * u)
    y = rho * (1 - np.cos(2 * np.pi * u))
    curve = np.stack([x, y, np.zeros_like(x)], axis=1)
    loop_len = float(np.sum(np.linalg.norm(np.diff(curve, axis=0), axis=1)))
    scale = loop * params.length / loop_len
    curve *= scale
    tail = (1.0 - loop) * params.length / 2.0
    start = curve[0] - np.array([tail, 0.0, 0.0])
    end = curve[-1] + np.array([tail, 0.0, 0.0])
    pts = np.concatenate([start[None], curve, end[None]])
    pts[:, :2] -= 0.5 * (pts[:, :2].max(0) + pts[:, :2].min(0))
    pts[:, 2] = params.radius
    # lift the later strand by a diameter around the crossing so it lies on top
    m = len(pts)
    dist = np.linalg.norm(pts[:, None, :2] - pts[None, :, :2], axis=-1)
    idx = np.arange(m)
    far = np.abs(idx[:, None] - idx[None, :]) > m // 4
    dist = np.where(far, dist, np.inf)
    i, j = np.unravel_index(np.argmin(dist), dist.shape)
    top = max(i, j)
    arc = cumulative_arc_length(pts)
    width = 6.0 * params.radius
    pts[:, 2] += 2.2 * params.radius * np.exp(-0.5 * ((arc - arc[top]) / width) ** 2)
    return prepare_initial(pts, params, n)


def pose16(left: np.ndarray, left_open: float, right: np.ndarray, right_open: float) -> np.ndarray:
    """Both arms' 8-value commands from positions (top-down grasp orientation)."""
    return np.concatenate([left, TOP_DOWN, [left_open], right, TOP_DOWN, [right_open]])


def drag_end_trajectory(
    particles: np.ndarray, target: np.ndarray, frames: int = 90, lift: float = 0.04
) -> np.ndarray:
    """Left gripper grasps particle 0, lifts it, carries it to `target` (xy), puts it down.

    The right gripper stays parked and open. Returns (T, 16) at 30 Hz.
    """
    p0 = np.asarray(particles[0], dtype=np.float64)
    goal = np.array([target[0], target[1], p0[2]])
    poses = []
    close_frames, release_frames = 6, 10
    move = frames - close_frames - release_frames
    for t in range(frames):
        if t < close_frames:
            pos, openv = p0, (1.0 if t < 2 else 0.0)
        elif t < close_frames + move:
            s = (t - close_frames + 1) / move
            s = s * s * (3 - 2 * s)
            pos = (1 - s) * p0 + s * goal
            pos = pos + np.array([0.0, 0.0, lift * np.sin(np.pi * s)])
            openv = 0.0
        else:
            pos, openv = goal + np.array([0.0, 0.0, 0.0]), 1.0
        poses.append(pose16(pos, openv, PARK_RIGHT, 1.0))
    return np.array(poses)


def two_hand_trajectory(
    particles: np.ndarray, frames: int = 90, lift: float = 0.12, spread: float = 0.0
) -> np.ndarray:
    """Both grippers grasp the rope ends, lift them and move them around (both arms busy)."""
    a = np.asarray(particles[0], dtype=np.float64)
    b = np.asarray(particles[-1], dtype=np.float64)
    poses = []
    for t in range(frames):
        if t < 3:
            poses.append(pose16(a, 1.0 if t == 0 else 0.0, b, 1.0 if t == 0 else 0.0))
            continue
        s = min(1.0, (t - 3) / max(1, frames // 2))
        s = s * s * (3 - 2 * s)
        phase = 2 * np.pi * (t - 3) / 60.0
        wob = 0.03 * np.array([np.sin(phase), np.cos(phase) - 1.0, 0.0])
        mid = 0.5 * (a + b)
        la = a + s * (np.array([0, 0, lift]) + spread * (a - mid)) + s * wob
        lb = b + s * (np.array([0, 0, lift]) + spread * (b - mid)) - s * wob
        poses.append(pose16(la, 0.0, lb, 0.0))
    return np.array(poses)
