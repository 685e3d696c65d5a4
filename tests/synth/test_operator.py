"""Scripted teleoperator: valid rig-rate output, grasps where planned, human-like variation."""

from __future__ import annotations

import numpy as np
import pytest

from core.synth.knots import make_layout
from core.synth.operator import RIG_RATE_HZ, _rope_point, script_demo, topdown_quat


@pytest.fixture(scope="module")
def demos():
    rng = np.random.default_rng(7)
    out = []
    for kind in ("overhand", "loop", "figure_eight", "s_curve") * 3:
        lay = make_layout(kind, 0.8, 0.005, rng)
        out.append((lay, script_demo(lay, rng)))
    return out


def test_output_is_a_valid_100hz_bimanual_trajectory(demos):
    for _, d in demos:
        T = len(d.t)
        assert d.poses.shape == (T, 16) and np.all(np.isfinite(d.poses))
        dt = np.diff(d.t)
        assert np.all(dt > 0)
        assert np.mean(dt) == pytest.approx(1.0 / RIG_RATE_HZ, rel=0.01)
        assert np.all(np.abs(dt - 0.01) < 0.001)
        for base in (0, 8):
            q = d.poses[:, base + 3 : base + 7]
            np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
            assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)  # sign-consistent
            opn = d.poses[:, base + 7]
            assert opn.min() >= 0.0 and opn.max() <= 1.0
            assert d.poses[:, base + 2].min() > 0.0  # never below the table
        assert 3.0 < d.duration < 9.0


def test_active_arm_closes_on_the_planned_rope_point(demos):
    for lay, d in demos:
        for arm, grasp in d.plan["arms"].items():
            base = 0 if arm == "left" else 8
            opn = d.poses[:, base + 7]
            closed = np.flatnonzero(opn < 0.5)
            assert len(closed) > 0
            # the last closing (a missed attempt closes too high first) happens at the rope
            starts = closed[np.r_[True, np.diff(closed) > 1]]
            k = starts[-1]
            p, _ = _rope_point(lay.centerline, grasp["s"])
            tcp = d.poses[k, base : base + 3]
            assert np.linalg.norm(tcp - p) < 0.015
            # gripper points down while grasping
            from scipy.spatial.transform import Rotation

            z_axis = Rotation.from_quat(d.poses[k, base + 3 : base + 7]).apply([0, 0, 1])
            assert z_axis[2] < -0.95
            # and it moved the rope point afterwards (the pull)
            later = d.poses[closed[-1], base : base + 3]
            assert np.linalg.norm(later - tcp) > 0.05
        if d.plan.get("missed_attempt"):
            arm = d.plan["missed_attempt"]
            base = 0 if arm == "left" else 8
            closed = np.flatnonzero(d.poses[:, base + 7] < 0.5)
            first = closed[0]
            assert d.poses[first, base + 2] > lay.centerline[:, 2].max() + 0.02


def test_grasps_near_crossings_and_variation(demos):
    phases = set()
    two_arm = 0
    for lay, d in demos:
        names = [p[0] for p in d.plan["phases"]]
        phases.update(names)
        two_arm += len(d.plan["arms"]) == 2
        if lay.crossings:
            g = d.plan["grasps"][0]
            ds = min(abs(g["s"] - c.s_over) for c in lay.crossings) * lay.length
            assert 0.015 < ds < 0.05  # beside a crossing, not on it
    assert {"hesitate", "probe", "descend_miss"} <= phases  # human-like variation occurs
    assert 0 < two_arm < len(demos)  # both one- and two-arm pulls


def test_deterministic_for_a_seed():
    lay = make_layout("loop", 0.7, 0.004, np.random.default_rng(3))
    a = script_demo(lay, np.random.default_rng(9))
    b = script_demo(lay, np.random.default_rng(9))
    np.testing.assert_array_equal(a.poses, b.poses)
    c = script_demo(lay, np.random.default_rng(10))
    assert a.poses.shape != c.poses.shape or np.abs(a.poses - c.poses).max() > 1e-3


def test_topdown_quaternion():
    from scipy.spatial.transform import Rotation

    q = topdown_quat(0.3)
    R = Rotation.from_quat(q).as_matrix()
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(R[:, 0], [np.cos(0.3), np.sin(0.3), 0], atol=1e-12)
