"""Two grippers on one rope close together or pulling apart: the twin must stay finite.

Regression for the playback divergence on generated demos (two grippers 1.6-2 cm apart both
held the same capsule; or two holds a few segments apart were pulled 7-11 cm apart, further than
the rope between them): the rigid holds fought the inextensible chain until XPBD gave NaN.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from core.sim.gripper import pick_segments
from core.sim.rope import RopeSim
from core.sim.scenes import pose16, straight_layout
from tests.sim.conftest import rope_length

pytestmark = pytest.mark.slow


def _pull_apart(params, gap: float, frames: int = 24, spread: float = 0.16):
    """Grasp a straight rope at +-gap/2 around its middle, then move the grippers apart."""
    pts = straight_layout(params, 40)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = RopeSim(pts, params, "cpu")
    a = np.array([-gap / 2, 0.0, params.radius])
    b = np.array([gap / 2, 0.0, params.radius])
    sim.set_grippers(pose16(a, 0.0, b, 0.0))
    first = sim.grasped_segments()
    worst = 0.0
    for t in range(1, frames + 1):
        s = t / frames
        move = np.array([spread / 2, 0.0, 0.05]) * s
        sim.step(pose16(a + move * [-1, 1, 1], 0.0, b + move, 0.0))
        p = sim.particles()
        assert np.isfinite(p).all(), f"rope diverged at frame {t}"
        worst = max(worst, abs(rope_length(p) / params.length - 1))
    return sim, first, worst


def test_grippers_on_one_capsule_hold_different_segments(warm_sim, rope_a):
    """Grippers 3 cm apart (capsules 2 cm): both used to grab the middle one and diverge."""
    sim, first, worst = _pull_apart(rope_a, gap=0.03)
    left, right = first
    assert left and right, "both grippers should hold the rope"
    assert not set(left) & set(right), f"both grippers hold segment(s) {set(left) & set(right)}"
    assert worst < 0.015, f"length changed by {100 * worst:.2f} %"


def test_grips_pulled_apart_slide_instead_of_stretching(warm_sim, rope_a):
    """Holds 2 free segments apart, grippers pulled 16 cm further apart: the rope slides."""
    sim, first, worst = _pull_apart(rope_a, gap=0.07)
    assert worst < 0.015, f"length changed by {100 * worst:.2f} %"
    now = sim.grasped_segments()
    assert all(now), "the grippers should still hold the rope after sliding"
    free_before = min(first[1]) - max(first[0]) - 1
    free_now = min(now[1]) - max(now[0]) - 1
    seg = rope_a.length / sim.n_seg
    assert free_now >= free_before + 0.16 / seg - 3, (first, now)
    grips = sim.gripper_state().poses[:, :3]
    assert np.linalg.norm(grips[1] - grips[0]) > 0.07 + 0.15  # they really moved apart
    assert sim.particles()[:, 2].max() > 0.04  # and still lift the rope


def test_grip_slides_off_the_rope_end_and_lets_go(warm_sim, rope_a):
    """Grasps near both ends pulled apart beyond the rope length: one end slips out."""
    pts = straight_layout(rope_a, 40)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = RopeSim(pts, rope_a, "cpu")
    a, b = pts[1].copy(), pts[-2].copy()
    sim.set_grippers(pose16(a, 0.0, b, 0.0))
    for t in range(1, 31):
        move = np.array([0.06, 0.0, 0.03]) * (t / 30)
        sim.step(pose16(a + move * [-1, 1, 1], 0.0, b + move, 0.0))
        assert np.isfinite(sim.particles()).all(), f"rope diverged at frame {t}"
    assert not all(sim.grasped_all()[0]), "an over-long pull must make a grip let go"
    assert sim.gripper_commands()[0, :, 7].max() == 0.0  # both still commanded closed


def test_pick_segments_skips_segments_the_other_gripper_holds():
    x = np.linspace(0.0, 0.1, 11)
    seg_a = np.stack([x[:-1], np.zeros(10), np.zeros(10)], 1)
    seg_b = np.stack([x[1:], np.zeros(10), np.zeros(10)], 1)
    tcp = np.array([0.043, 0.0, 0.0])
    assert pick_segments(tcp, seg_a, seg_b, 0.02) == [4, 3]
    assert pick_segments(tcp, seg_a, seg_b, 0.02, taken=[4, 5]) == [3, 2]
    assert pick_segments(tcp, seg_a, seg_b, 0.005, taken=[3, 4]) == []
