"""Rope-twin physics on real Newton XPBD (CPU): contact, stretch, grasp, release, catenary."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import brentq

from core.sim.rope import RopeSim
from core.sim.scenes import (
    PARK_RIGHT,
    drag_end_trajectory,
    hairpin_layout,
    pose16,
    straight_layout,
)
from tests.sim.conftest import rope_length

pytestmark = pytest.mark.slow


def _sim(points, params, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return RopeSim(points, params, "cpu", **kw)


def test_dragged_strand_never_passes_through_the_other(warm_sim, rope_a):
    """A U-laid rope's end is dragged over its other strand: centrelines stay >= 1.9 r apart."""
    pts = hairpin_layout(rope_a, 40)
    sim = _sim(pts, rope_a)
    settled = sim.settle(0.3)
    target = (settled[0, 0] + 0.1, settled[:, 1].max() + 0.14)
    traj = drag_end_trajectory(settled, target, frames=60, lift=0.03)
    sim.set_grippers(traj[0])
    closest = np.inf
    crossed = False
    for t in range(1, len(traj)):
        sim.step(traj[t])
        p = sim.particles().astype(np.float64)
        closest = min(closest, sim.min_strand_distance())
        crossed |= bool(p[0, 1] > settled[:, 1].max())
    assert crossed, "the dragged end never got past the other strand"
    assert closest >= 1.9 * rope_a.radius, f"strands came to {closest / rope_a.radius:.2f} r"


def _slack_arc(params, n: int, chord: float) -> np.ndarray:
    """The rope laid on the table as a circular arc whose ends are `chord` x length apart."""
    from core.sim.rope import prepare_initial

    c = chord * params.length
    R = brentq(lambda R: 2 * R * np.arcsin(c / (2 * R)) - params.length, c / 2 + 1e-6, 100.0)
    phi = np.arcsin(c / (2 * R))
    a = np.linspace(-phi, phi, 400)
    pts = np.stack([R * np.sin(a), R * np.cos(a) - R * np.cos(phi), np.full_like(a, params.radius)])
    return prepare_initial(pts.T, params, n)


def test_two_gripper_pull_apart_until_taut_keeps_length(warm_sim, rope_a):
    """A slack rope (an arc, ends 0.7 L apart) is grasped 10 % in from each end and pulled
    apart on the table to 5 % past the length of rope between the grips: the rope ends taut
    and straight between them, the grips still hold it (having slid along it instead of
    stretching it), and its length never changes by 1.5 % or more."""
    pts = _slack_arc(rope_a, 40, chord=0.7)
    k = 4
    between = rope_length(pts[k : len(pts) - k])
    a, b = pts[k].copy(), pts[-1 - k].copy()
    sim = _sim(pts, rope_a)
    sim.set_grippers(pose16(a, 0.0, b, 0.0))
    held0 = sim.grasped_segments()
    assert sim.grasped_all()[0].all()
    mid, u = 0.5 * (a + b), (b - a) / np.linalg.norm(b - a)
    span0, span1 = float(np.linalg.norm(b - a)), 1.05 * between
    worst = 0.0
    for t in range(1, 91):  # 2 s pulling apart, then 1 s held
        span = span0 + min(t / 60, 1.0) * (span1 - span0)
        sim.step(pose16(mid - u * span / 2, 0.0, mid + u * span / 2, 0.0))
        worst = max(worst, abs(rope_length(sim.particles()) / rope_a.length - 1))
    p = sim.particles().astype(np.float64)
    inner = p[k : len(p) - k]
    straight = np.linalg.norm(inner[-1] - inner[0]) / rope_length(inner)
    assert straight > 0.99, f"not taut: chord / length {straight:.4f} between the grips"
    assert sim.grasped_all()[0].all(), "a grip let go"
    assert sim.grasped_segments() != held0, "the grips never slid: the pull was not taut"
    assert worst < 0.015, f"length changed by {100 * worst:.2f} %"


def test_grasped_point_follows_then_rope_falls_back(warm_sim, rope_a):
    pts = straight_layout(rope_a, 40)
    sim = _sim(pts, rope_a)
    start = pts[0].copy()
    sim.set_grippers(pose16(start, 0.0, PARK_RIGHT, 1.0))
    assert sim.gripper_state().grasped.tolist() == [True, False]
    worst = 0.0
    pos = start
    for t in range(1, 46):
        pos = start + np.array([0.1, 0.15, 0.15]) * (t / 45)
        sim.step(pose16(pos, 0.0, PARK_RIGHT, 1.0))
        worst = max(worst, float(np.linalg.norm(sim.particles()[0] - pos)))
    assert worst < 0.005, f"grasped end lagged {1000 * worst:.1f} mm behind the gripper"
    assert sim.particles()[0, 2] > 0.14
    for _ in range(45):  # open: the rope drops back onto the table
        sim.step(pose16(pos, 1.0, PARK_RIGHT, 1.0))
    assert not sim.gripper_state().grasped.any()
    p = sim.particles()
    assert p[:, 2].max() < 3.0 * rope_a.radius, f"rope still {p[:, 2].max():.3f} m high"
    assert p[:, 2].min() > 0.5 * rope_a.radius


def _catenary_sag(length: float, span: float) -> float:
    a = brentq(lambda a: 2 * a * np.sinh(span / (2 * a)) - length, 1e-3, 1e3)
    return a * (np.cosh(span / (2 * a)) - 1)


def test_hanging_rope_matches_catenary(warm_sim):
    """Hung between two grasped ends at span D = 0.6 L: sag within 10 % of the catenary."""
    from core.data.rope_params import ROPE_PRESETS

    params = ROPE_PRESETS["rope_a"].with_(n_particles=40)  # the softest preset
    pts = straight_layout(params, 40)
    sim = _sim(pts, params)
    a, b = pts[0].copy(), pts[-1].copy()
    sim.set_grippers(pose16(a, 0.0, b, 0.0))
    height = 0.6
    span = 0.6 * params.length
    for t in range(1, 61):  # lift and bring the ends together
        s = t / 60
        s = s * s * (3 - 2 * s)
        la = a + s * np.array([(params.length - span) / 2, 0, height])
        lb = b + s * np.array([-(params.length - span) / 2, 0, height])
        sim.step(pose16(la, 0.0, lb, 0.0))
    sags = []
    for t in range(90):  # hold still and let the swing die down
        sim.step(pose16(la, 0.0, lb, 0.0))
        if t >= 60:
            p = sim.particles().astype(np.float64)
            sags.append(p[0, 2] - p[:, 2].min())
    # the held segments are rigid: compare the free part between where the rope leaves them
    p = sim.particles().astype(np.float64)
    held_left, held_right = sim.grasped_segments()
    assert held_left and held_right
    n_held = max(held_left) + 1
    assert sim.n_seg - min(held_right) == n_held
    k = int(round(n_held / sim.n_seg * (len(p) - 1)))
    left, right = p[k], p[len(p) - 1 - k]
    free_len = rope_length(p[k : len(p) - k])
    free_span = float(np.linalg.norm(right[:2] - left[:2]))
    sag = float(np.mean(sags)) - (p[0, 2] - 0.5 * (left[2] + right[2]))
    expect = _catenary_sag(free_len, free_span)
    assert abs(sag - expect) / expect < 0.10, f"sag {sag:.4f} m vs catenary {expect:.4f} m"


def test_settle_keeps_the_crossing(warm_sim, rope_a):
    """A perceived state with one crossing settles onto the table with the same strand on top."""
    from core.sim.geometry import crossings
    from core.sim.scenes import crossing_layout

    pts = crossing_layout(rope_a, 40, loop=0.5)
    before = crossings(pts)
    assert len(before) == 1
    settled = _sim(pts, rope_a).settle(1.0)
    after = crossings(settled)
    assert [c[2] for c in after] == [c[2] for c in before]
    assert settled[:, 2].max() < 3.5 * rope_a.radius  # at rest on the table / on the other strand
    assert settled[:, 2].min() > 0.8 * rope_a.radius
