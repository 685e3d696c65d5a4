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


@pytest.mark.parametrize("span", [0.4, 0.6, 0.8])
def test_hanging_rope_keeps_length_and_matches_catenary(warm_sim, span):
    """Both ends held, hung at span x L (rope_a with 1 % of its bending stiffness, 100 points):
    the rope is within 0.5 % of its rest length and its sag within 2 % of the inextensible
    catenary of the free rope's rest length (scipy), the grips still holding. The catenary has
    no bending stiffness; rope_a's own holds the sag 2 % short of it at span 0.4."""
    from core.data.rope_params import ROPE_PRESETS
    from core.sim.accuracy import catenary_sag, hang

    rope_a = ROPE_PRESETS["rope_a"]
    r = hang(rope_a.with_(bend_stiffness=0.01 * rope_a.bend_stiffness), span)
    assert r["stretch"] <= 0.005, f"hanging rope stretched {100 * r['stretch']:.2f} %"
    assert abs(r["sag_error"]) <= 0.02, f"sag {r['sag']:.4f} m vs catenary {r['catenary_sag']:.4f}"
    # the reference itself: a nearly taut chain sags as the parabola sqrt(3 D (L - D) / 8)
    assert catenary_sag(1.0, 0.99) == pytest.approx(np.sqrt(3 * 0.99 * 0.01 / 8), rel=0.01)


def test_rope_lifted_by_one_end_keeps_length(warm_sim):
    """One end lifted 1 m, the whole rope hanging from the grip: within 1 % of its rest length."""
    from core.data.rope_params import ROPE_PRESETS
    from core.sim.accuracy import lift

    r = lift(ROPE_PRESETS["rope_a"])
    assert r["held"]
    assert r["lowest"] > 0.1, "the rope should hang clear of the table"
    assert r["stretch"] <= 0.01, f"lifted rope stretched {100 * r['stretch']:.2f} %"


def test_two_hand_lift_keeps_the_crossing_apart(warm_sim):
    """A rope with a crossing lifted and wobbled by both ends: capsules never closer than 1.9 r
    and the rope within 1 % of its length throughout."""
    from core.data.rope_params import ROPE_PRESETS
    from core.sim.accuracy import two_hand_lift

    r = two_hand_lift(ROPE_PRESETS["rope_a"])
    assert r["finite"]
    assert r["min_margin_r"] >= 1.9, f"strands came to {r['min_margin_r']:.2f} r"
    assert r["max_stretch"] <= 0.01, f"stretched {100 * r['max_stretch']:.2f} %"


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


def test_a_resting_arc_stays_where_it_lies(warm_sim):
    """A constant-curvature arc on the table, grippers parked: it stops moving within 1 s, as
    the world rope does (benchmarks/twin_hold_bench.py measures the demos' ropes too)."""
    from core.data.rope_params import ROPE_PRESETS
    from core.fidelity.rope_distance import rope_distance
    from core.sim.playback import playback

    params = ROPE_PRESETS["rope_a"]
    th = np.linspace(0.0, params.length / 0.15, params.n_particles)
    z = np.full_like(th, params.radius + 2e-4)
    pts = np.stack([0.15 * np.cos(th), 0.15 * np.sin(th), z], 1)
    still = np.tile(pose16(np.array([-0.6, 0.0, 0.5]), 1.0, PARK_RIGHT, 1.0), (61, 1))
    rope = playback(pts, still, params, settle_seconds=0.0).particles
    assert rope_distance(pts, rope[30]).mean < 2e-3  # no jump at the start
    assert rope_distance(rope[30], rope[60]).mean < 3e-4  # and no creep once at rest


def test_cantilever_reads_a_stiffer_rope_as_stiffer(warm_sim):
    """The elastica reference matches small-deflection beam theory (q L^4 / 8 EI) and inverts
    itself; the twin's cantilever drops less the stiffer its rope, and realises the set bending
    stiffness within 2x at rope_a's and at rope_d's range (what issue 13's fit relies on: with
    bend and stretch solved apart, a set 1e-3 N m^2 realised 1.4e-4)."""
    from core.data.rope_params import ROPE_PRESETS
    from core.sim.accuracy import apparent_bend_stiffness, cantilever, heavy_cantilever_drop

    q = 0.045 * 9.81
    assert heavy_cantilever_drop(1.0, q, 0.15) == pytest.approx(q * 0.15**4 / 8, rel=1e-3)
    drop = heavy_cantilever_drop(1e-4, q, 0.15)
    assert apparent_bend_stiffness(drop, q, 0.15) == pytest.approx(1e-4, rel=1e-3)
    rope = ROPE_PRESETS["rope_a"]
    soft = cantilever(rope.with_(bend_stiffness=1e-4))
    stiff = cantilever(rope.with_(bend_stiffness=1e-3))
    assert stiff["drop"] < 0.8 * soft["drop"], (soft, stiff)
    assert 0.5e-4 < soft["apparent_bend"] < 2e-4, soft
    assert 0.5e-3 < stiff["apparent_bend"] < 2e-3, stiff


@pytest.mark.parametrize("direction", ["along", "across"])
def test_a_thrown_rope_slides_to_a_stop(warm_sim, direction):
    """A straight rope_a set moving at 0.25 m/s on the table, along or across its length, slides
    v^2 / (2 mu g) to a stop (within 25 %), as Coulomb friction says. Across, rigid capsules
    roll unless their spin is resisted (without the rolling resistance: 113 mm for 5.3)."""
    from core.data.rope_params import ROPE_PRESETS
    from core.sim.model import PARKED_POSES

    rope = ROPE_PRESETS["rope_a"]
    sim = RopeSim(straight_layout(rope, 100), rope)
    sim.settle(0.5)
    before = sim.particles().copy()
    qd = sim.state_0.body_qd.numpy()
    qd[: sim.n_seg] = 0.0
    qd[: sim.n_seg, 0 if direction == "along" else 1] = 0.25
    sim.state_0.body_qd.assign(qd)
    parked = PARKED_POSES.reshape(-1)
    for _ in range(30):
        sim.step(parked)
    slid = np.linalg.norm((sim.particles() - before).mean(axis=0))
    expected = 0.25**2 / (2 * rope.friction * 9.81)
    assert slid == pytest.approx(expected, rel=0.25), (slid, expected)
