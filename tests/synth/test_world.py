"""World rope: settled layouts keep their over/under; executed teleop grasps and moves the rope."""

from __future__ import annotations

import numpy as np
import pytest

from core.synth.knots import KNOT_CROSSINGS, find_crossings, same_topology
from core.synth.world import execute, grasp_events, make_settled_layout, world_params


@pytest.fixture(scope="module")
def stiff_world():
    from core.data.rope_params import ROPE_PRESETS

    return world_params(ROPE_PRESETS["rope_d"], n_particles=120)


@pytest.mark.parametrize("kind", ["overhand", "figure_eight"])
def test_settled_knot_keeps_its_crossings(stiff_world, kind):
    settled = make_settled_layout(kind, stiff_world, np.random.default_rng(4), seconds=0.5)
    assert settled.particles.shape == (120, 3)
    assert len(settled.crossings) == KNOT_CROSSINGS[kind]
    assert same_topology(settled.layout.crossings, settled.crossings)
    r = stiff_world.radius
    for c in settled.crossings:
        assert c.gap > 1.4 * r  # the upper strand still rests on the lower one
    assert settled.particles[:, 2].min() > 0.5 * r  # on the table, not in it
    seg = np.linalg.norm(np.diff(settled.particles, axis=0), axis=1)
    assert seg.sum() == pytest.approx(stiff_world.length, rel=0.02)


def test_executed_grasp_moves_the_rope(stiff_world):
    from core.data.teleop import resample
    from core.synth.knots import KnotLayout
    from core.synth.operator import script_demo

    rng = np.random.default_rng(8)
    settled = make_settled_layout("loop", stiff_world, rng, seconds=0.3)
    seen = KnotLayout("loop", settled.particles, settled.crossings, stiff_world.radius)
    op = script_demo(seen, rng, duration_scale=0.5)
    t30, poses30 = resample(op.t, op.poses, fps=30)
    res = execute(settled.particles, poses30, stiff_world, settle_seconds=0.1)
    assert res.particles.shape == (len(poses30), 120, 3)
    events = grasp_events(res.grasped, t30, res.particles, poses30)
    grasps = [e for e in events if e["type"] == "grasp"]
    assert {e["arm"] for e in grasps} == set(op.plan["arms"])
    for e in grasps:
        assert e["distance"] < 0.02  # the rope point is in the gripper
        planned = op.plan["arms"][e["arm"]]["s"]
        assert abs(e["s"] - planned) < 0.05
    # the pull displaced the rope near the grasp point
    moved = np.linalg.norm(res.particles[-1] - res.particles[0], axis=1).max()
    assert moved > 0.03
    # frame 0 is the settled rope with the same crossings
    assert same_topology(settled.crossings, find_crossings(res.particles[0].astype(np.float64)))


def test_grasp_events_from_flags():
    T = 6
    grasped = np.zeros((T, 2), dtype=bool)
    grasped[2:5, 0] = True
    particles = np.zeros((T, 3, 3))
    particles[:, :, 0] = [0.0, 0.5, 1.0]
    poses = np.zeros((T, 16))
    poses[:, 0] = 0.5
    ev = grasp_events(grasped, np.arange(T) / 30, particles, poses)
    assert [(e["arm"], e["type"], e["frame"]) for e in ev] == [
        ("left", "grasp", 2),
        ("left", "release", 5),
    ]
    assert ev[0]["s"] == pytest.approx(0.5) and ev[0]["distance"] == pytest.approx(0.0)
