"""Scripted "human" bimanual teleoperator: approach, grasp near a crossing, pull; at 100 Hz.

The script plans phases (approach from above, hesitate, probe, descend, close, pull, release,
retreat) for each arm and joins the waypoints with minimum-jerk motion; on top come what a
person at a teleoperation rig does: slow drift and tremor in the hand, uneven speeds, pauses,
re-aiming above the target and now and then a grasp closed too early that misses and is
retried. Output is what the rig records: 100 Hz timestamps and (T, 16) poses,
per arm `[x, y, z, qx, qy, qz, qw, openness]` (xyzw), left then right.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.data.polyline import cumulative_arc_length
from core.synth.knots import KnotLayout

RIG_RATE_HZ = 100.0
HOME_HEIGHT = 0.22  # [m] TCP height of the resting pose above the table
HOVER = 0.06  # [m] height above the rope where the descent starts
ARMS = ("left", "right")


@dataclass
class ArmTarget:
    """Where one arm should be at the end of a phase (None fields keep the previous value)."""

    pos: np.ndarray | None = None
    yaw: float | None = None
    open: float | None = None


@dataclass
class Phase:
    """A stretch of the script: its duration and the target of each arm (None = hold still)."""

    name: str
    duration: float
    left: ArmTarget | None = None
    right: ArmTarget | None = None


@dataclass
class OperatorDemo:
    """One scripted teleoperation: rig-rate samples and the plan that produced them."""

    t: np.ndarray  # (T,) seconds at ~100 Hz (with timestamp jitter)
    poses: np.ndarray  # (T, 16)
    phases: list[Phase]
    plan: dict[str, Any] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])


def topdown_quat(yaw: float, tilt: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """xyzw quaternion of a gripper pointing down (+z approach = world -z), fingers along yaw.

    The gripper's x axis (finger opening direction) is at angle `yaw` in the table plane;
    `tilt` adds small rotations about the world x and y axes (radians).
    """
    from scipy.spatial.transform import Rotation

    down = Rotation.from_quat([1.0, 0.0, 0.0, 0.0])  # 180 deg about x: z -> -z
    r = Rotation.from_euler("xyz", [tilt[0], tilt[1], yaw]) * down
    q = r.as_quat()
    return q if q[3] >= 0 else -q


def _min_jerk(u: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling s(u) for u in [0, 1]."""
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def _smooth_noise(rng: np.random.Generator, n: int, dt: float, tau: float, sigma: float, dim: int):
    """Ornstein-Uhlenbeck noise (n, dim): correlation time `tau`, stationary std `sigma`."""
    a = np.exp(-dt / tau)
    b = sigma * np.sqrt(1 - a * a)
    out = np.empty((n, dim))
    x = rng.normal(0.0, sigma, dim)
    w = rng.normal(0.0, 1.0, (n, dim))
    for k in range(n):
        x = a * x + b * w[k]
        out[k] = x
    return out


def _rope_point(centerline: np.ndarray, s_frac: float) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit tangent (xy) of the centerline at arc-length fraction `s_frac`."""
    s = cumulative_arc_length(centerline)
    s = s / s[-1]
    p = np.array([np.interp(s_frac, s, centerline[:, k]) for k in range(3)])
    ds = 0.01
    a = np.array([np.interp(max(0, s_frac - ds), s, centerline[:, k]) for k in range(2)])
    b = np.array([np.interp(min(1, s_frac + ds), s, centerline[:, k]) for k in range(2)])
    tng = b - a
    return p, tng / (np.linalg.norm(tng) + 1e-12)


def _grasp_yaw(tangent: np.ndarray, rng: np.random.Generator) -> float:
    """Yaw that puts the finger opening axis across the rope (+ a human's few degrees off)."""
    yaw = np.arctan2(tangent[1], tangent[0]) + np.pi / 2
    yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2  # fingers are symmetric: keep |yaw| <= 90 deg
    return float(yaw + rng.normal(0.0, np.radians(6.0)))


def _clear_of_crossings(s_frac: float, layout: KnotLayout, min_ds: float) -> bool:
    return all(
        abs(s_frac - c.s_over) > min_ds and abs(s_frac - c.s_under) > min_ds
        for c in layout.crossings
    )


def choose_grasps(layout: KnotLayout, rng: np.random.Generator) -> list[dict[str, Any]]:
    """Grasp points a person would pick: near a crossing on its over strand, or along the rope.

    Returns 1 or 2 grasps, each {"s": fraction, "why": str}. A second grasp (two-arm pull)
    takes the other strand of the crossing or a tail on the far side.
    """
    length = layout.length
    offset = lambda: rng.uniform(0.02, 0.045) / length  # noqa: E731  (2-4.5 cm beside it)
    grasps = []
    if layout.crossings:
        c = layout.crossings[int(rng.integers(len(layout.crossings)))]
        for _ in range(20):
            s1 = float(np.clip(c.s_over + rng.choice([-1, 1]) * offset(), 0.02, 0.98))
            if _clear_of_crossings(s1, layout, 0.6 * 0.02 / length):
                break
        grasps.append({"s": s1, "why": "over strand beside a crossing", "crossing": c.to_dict()})
        if rng.random() < 0.55:
            if rng.random() < 0.5:
                s2 = float(np.clip(c.s_under + rng.choice([-1, 1]) * offset(), 0.02, 0.98))
                why = "under strand of the same crossing"
            else:
                s2 = float(rng.uniform(0.04, 0.12) if s1 > 0.5 else rng.uniform(0.88, 0.96))
                why = "tail on the far side"
            if abs(s2 - s1) * length > 0.06:
                grasps.append({"s": s2, "why": why})
    else:
        s1 = float(rng.choice([rng.uniform(0.08, 0.3), rng.uniform(0.7, 0.92)]))
        grasps.append({"s": s1, "why": "along the rope"})
        if rng.random() < 0.5:
            s2 = float(np.clip(1.0 - s1 + rng.normal(0.0, 0.05), 0.05, 0.95))
            if abs(s2 - s1) * length > 0.1:
                grasps.append({"s": s2, "why": "other half of the rope"})
    return grasps


def script_demo(
    layout: KnotLayout,
    rng: np.random.Generator,
    duration_scale: float = 1.0,
    rate_hz: float = RIG_RATE_HZ,
    max_duration: float | None = None,
) -> OperatorDemo:
    """Plan and sample one bimanual teleoperation on `layout` (the rope as the person sees it).

    `duration_scale` < 1 speeds every phase up (used for small test demos); `max_duration`
    cuts the recording. The arm nearer each grasp point takes it (left arm at +y).
    """
    cl = np.asarray(layout.centerline, dtype=np.float64)
    centre = cl[:, :2].mean(axis=0)
    grasps = choose_grasps(layout, rng)
    home = {
        "left": np.array([centre[0] - 0.05, 0.26, HOME_HEIGHT]) + rng.normal(0, 0.015, 3),
        "right": np.array([centre[0] - 0.05, -0.26, HOME_HEIGHT]) + rng.normal(0, 0.015, 3),
    }
    home_yaw = {"left": rng.normal(0.0, 0.15), "right": rng.normal(0.0, 0.15)}
    # assign grasps to arms by y (left arm at +y)
    pts = [_rope_point(cl, g["s"]) for g in grasps]
    if len(grasps) == 1:
        arm = "left" if pts[0][0][1] > centre[1] + rng.normal(0, 0.02) else "right"
        assignment = {arm: 0}
    else:
        first_left = pts[0][0][1] >= pts[1][0][1]
        assignment = {"left": 0, "right": 1} if first_left else {"left": 1, "right": 0}
    active = list(assignment)
    plan: dict[str, Any] = {"grasps": grasps, "arms": {a: grasps[i] for a, i in assignment.items()}}
    sc = duration_scale

    def dur(lo: float, hi: float) -> float:
        return float(rng.uniform(lo, hi) * sc)

    targets: dict[str, dict[str, Any]] = {}
    for arm, gi in assignment.items():
        p, tng = pts[gi]
        yaw = _grasp_yaw(tng, rng)
        grasp_pos = p + np.array([*rng.normal(0.0, 0.003, 2), rng.uniform(0.0, 0.004)])
        # pull away from the knot's centre, a little up; with two arms: apart from each other
        away = p[:2] - centre
        if np.linalg.norm(away) < 1e-3:
            away = np.array([np.cos(yaw), np.sin(yaw)])
        away = away / np.linalg.norm(away)
        ang = rng.normal(0.0, np.radians(25.0))
        away = np.array(
            [
                away[0] * np.cos(ang) - away[1] * np.sin(ang),
                away[0] * np.sin(ang) + away[1] * np.cos(ang),
            ]
        )
        dist = rng.uniform(0.07, 0.15)
        lift = rng.uniform(0.02, 0.08)
        pull_end = grasp_pos + np.array([*(away * dist), lift])
        targets[arm] = {"grasp": grasp_pos, "yaw": yaw, "pull": pull_end}
    plan["targets"] = {
        a: {k: np.asarray(v).tolist() for k, v in d.items()} for a, d in targets.items()
    }

    phases: list[Phase] = [Phase("start", dur(0.15, 0.4))]

    def both(name, duration, fn):
        phases.append(Phase(name, duration, **{a: fn(a) for a in active}))

    # approach to hover above the grasp points (arms not in use stay home)
    both(
        "approach",
        dur(0.8, 1.3),
        lambda a: ArmTarget(
            targets[a]["grasp"]
            + np.array([*rng.normal(0, 0.012, 2), HOVER + rng.uniform(0, 0.03)]),
            targets[a]["yaw"] + rng.normal(0, 0.1),
            1.0,
        ),
    )
    if rng.random() < 0.5:  # hesitation: hold above the rope, looking
        both("hesitate", dur(0.2, 0.5), lambda a: ArmTarget(None, None, None))
    if rng.random() < 0.4:  # probing: re-aim sideways above the target
        both(
            "probe",
            dur(0.25, 0.45),
            lambda a: ArmTarget(
                targets[a]["grasp"] + np.array([*rng.normal(0, 0.015, 2), HOVER * 0.6]),
                targets[a]["yaw"],
                None,
            ),
        )
    if rng.random() < 0.3:  # sub-optimal attempt: closes too high, misses, opens, retries
        miss_arm = active[int(rng.integers(len(active)))]
        miss = targets[miss_arm]["grasp"] + np.array(
            [*rng.normal(0, 0.006, 2), rng.uniform(0.035, 0.05)]
        )
        phases.append(
            Phase("descend_miss", dur(0.35, 0.5), **{miss_arm: ArmTarget(miss, None, None)})
        )
        phases.append(Phase("close_miss", dur(0.2, 0.3), **{miss_arm: ArmTarget(None, None, 0.05)}))
        phases.append(Phase("open_again", dur(0.2, 0.3), **{miss_arm: ArmTarget(None, None, 1.0)}))
        up = targets[miss_arm]["grasp"] + np.array([0.0, 0.0, HOVER * 0.7])
        phases.append(Phase("back_up", dur(0.25, 0.4), **{miss_arm: ArmTarget(up, None, None)}))
        plan["missed_attempt"] = miss_arm
    # descend onto the rope, close
    both(
        "descend", dur(0.45, 0.7), lambda a: ArmTarget(targets[a]["grasp"], targets[a]["yaw"], None)
    )
    both("close", dur(0.25, 0.35), lambda a: ArmTarget(None, None, float(rng.uniform(0.0, 0.1))))
    phases.append(Phase("settle_grip", dur(0.05, 0.2)))
    # pull: with two arms the second may lag (one pulls, the other holds then follows)
    if len(active) == 2 and rng.random() < 0.4:
        lead = active[int(rng.integers(2))]
        lag = next(a for a in active if a != lead)
        phases.append(
            Phase(
                "pull_lead", dur(0.6, 1.0), **{lead: ArmTarget(targets[lead]["pull"], None, None)}
            )
        )
        phases.append(
            Phase(
                "pull_follow", dur(0.5, 0.9), **{lag: ArmTarget(targets[lag]["pull"], None, None)}
            )
        )
    else:
        both("pull", dur(0.9, 1.5), lambda a: ArmTarget(targets[a]["pull"], None, None))
    if rng.random() < 0.3:
        both("hold", dur(0.1, 0.4), lambda a: ArmTarget(None, None, None))
    both("release", dur(0.2, 0.35), lambda a: ArmTarget(None, None, 1.0))
    both(
        "retreat",
        dur(0.4, 0.7),
        lambda a: ArmTarget(
            targets[a]["pull"] + np.array([0, 0, rng.uniform(0.06, 0.1)]), None, None
        ),
    )
    t, poses = sample_phases(phases, home, home_yaw, rng, rate_hz)
    if max_duration is not None:
        keep = t <= t[0] + max_duration
        t, poses = t[keep], poses[keep]
    plan["phases"] = [(p.name, p.duration) for p in phases]
    return OperatorDemo(t, poses, phases, plan)


def sample_phases(
    phases: list[Phase],
    home: dict[str, np.ndarray],
    home_yaw: dict[str, float],
    rng: np.random.Generator,
    rate_hz: float = RIG_RATE_HZ,
) -> tuple[np.ndarray, np.ndarray]:
    """Sample the phase plan at `rate_hz` with minimum-jerk motion and human hand noise."""
    total = sum(p.duration for p in phases)
    n = int(np.floor(total * rate_hz)) + 1
    dt = 1.0 / rate_hz
    tt = np.arange(n) * dt
    poses = np.zeros((n, 16))
    for k, arm in enumerate(ARMS):
        pos = np.array(home[arm], dtype=np.float64)
        yaw = float(home_yaw[arm])
        opn = 1.0
        P = np.empty((n, 3))
        Y = np.empty(n)
        Op = np.empty(n)
        t0 = 0.0
        for ph in phases:
            tgt: ArmTarget | None = getattr(ph, arm)
            p1 = pos if tgt is None or tgt.pos is None else np.asarray(tgt.pos, dtype=np.float64)
            y1 = yaw if tgt is None or tgt.yaw is None else float(tgt.yaw)
            o1 = opn if tgt is None or tgt.open is None else float(tgt.open)
            sel = (tt >= t0 - 1e-12) & (tt <= t0 + ph.duration + 1e-12)
            u = np.clip((tt[sel] - t0) / max(ph.duration, 1e-9), 0.0, 1.0)
            m = _min_jerk(u)
            P[sel] = pos + m[:, None] * (p1 - pos)
            Y[sel] = yaw + m * (y1 - yaw)
            Op[sel] = opn + m * (o1 - opn)
            pos, yaw, opn, t0 = p1, y1, o1, t0 + ph.duration
        # hand noise: slow drift (mm) + tremor (sub-mm), rotation wobble (deg)
        P = P + _smooth_noise(rng, n, dt, 0.6, 0.0015, 3) + rng.normal(0.0, 0.0003, (n, 3))
        P[:, 2] = np.maximum(P[:, 2], 0.002)  # the rig stops the TCP at the table
        Y = Y + _smooth_noise(rng, n, dt, 0.8, np.radians(1.5), 1)[:, 0]
        tilt = _smooth_noise(rng, n, dt, 0.8, np.radians(2.0), 2)
        from scipy.spatial.transform import Rotation

        down = Rotation.from_quat([1.0, 0.0, 0.0, 0.0])
        eul = np.column_stack([tilt, Y])
        q = (Rotation.from_euler("xyz", eul) * down).as_quat()
        # sign-consistent along time, starting with w >= 0
        if q[0, 3] < 0:
            q[0] = -q[0]
        for i in range(1, n):
            if np.dot(q[i], q[i - 1]) < 0:
                q[i] = -q[i]
        Op = np.clip(Op + rng.normal(0.0, 0.004, n), 0.0, 1.0)
        base = 8 * k
        poses[:, base : base + 3] = P
        poses[:, base + 3 : base + 7] = q
        poses[:, base + 7] = Op
    # rig timestamps: 100 Hz with sub-millisecond jitter, strictly increasing
    t = tt + rng.uniform(-0.0004, 0.0004, n)
    t[0] = 0.0
    return t, poses
