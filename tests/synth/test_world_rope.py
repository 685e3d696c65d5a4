"""The world is not the twin: Newton's VBD cable with hidden parameters, finer than the twin.

The twin replayed from the world's true start drifts clearly from a world whose parameters
differ, and stays within discretisation of a world configured equal to the twin.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from core.data.rope_params import ROPE_PRESETS
from core.synth.world import execute, make_settled_layout, world_params
from core.synth.world_rope import (
    SEGMENT_FACTOR,
    VBD_BEND_GAIN_M2,
    WorldRope,
    draw_world_params,
    twin_segments,
    world_segments,
)


def test_world_params_are_drawn_around_the_catalogue_and_seeded():
    from core.synth.generate import rope_rng

    nominal = ROPE_PRESETS["rope_b"]
    draws = [draw_world_params(nominal, np.random.default_rng(s)) for s in range(200)]
    bend = np.array([d.bend_stiffness / nominal.bend_stiffness for d in draws])
    assert 0.3 <= bend.min() < 0.45 and 2.3 < bend.max() <= 3.0
    fric = np.array([d.friction / nominal.friction for d in draws])
    assert 0.5 <= fric.min() and fric.max() <= 1.5
    mass = np.array([d.mass_per_m / nominal.mass_per_m for d in draws])
    assert 0.8 <= mass.min() and mass.max() <= 1.2
    assert all(d.radius == nominal.radius and d.length == nominal.length for d in draws)
    assert draws[0].segments == world_segments(nominal) == SEGMENT_FACTOR * twin_segments(nominal)
    assert SEGMENT_FACTOR >= 4
    # one rope, one set of true parameters for all its demos; another rope or seed differs
    a = draw_world_params(nominal, rope_rng(0, "rope_b"))
    assert a == draw_world_params(nominal, rope_rng(0, "rope_b"))
    assert a != draw_world_params(nominal, rope_rng(1, "rope_b"))
    assert a.factors != draw_world_params(nominal, rope_rng(0, "rope_c")).factors


def test_vbd_world_settles_grasps_and_releases():
    from core.sim.scenes import crossing_layout, drag_end_trajectory

    nominal = ROPE_PRESETS["rope_a"]
    wp = world_params(nominal)
    assert wp.model == "vbd"
    assert wp.segments == world_segments(nominal) >= 4 * twin_segments(nominal)
    sim = WorldRope(crossing_layout(nominal, 100, loop=0.5), wp)
    rest = sim.settle(0.3)
    assert rest.shape == (wp.segments + 1, 3)
    length = np.linalg.norm(np.diff(rest, axis=0), axis=1).sum()
    assert length == pytest.approx(nominal.length, rel=0.01)
    assert rest[:, 2].min() > 0.6 * nominal.radius
    traj = drag_end_trajectory(rest, (0.0, rest[:, 1].max() + 0.1), frames=30, lift=0.03)
    sim.set_grippers(traj[0])
    follow = 0.0
    for t in range(1, len(traj)):
        held = sim.grasped()[0]
        sim.step(traj[t])
        if held and sim.grasped()[0]:
            follow = max(follow, float(np.linalg.norm(sim.nodes()[0] - traj[t, :3])))
    assert not sim.grasped()[0]  # the trajectory opens at the end: released
    assert 0.0 < follow < 0.01  # the held end went where the gripper went
    final = sim.settle(0.3)
    assert final[0, 1] > rest[:, 1].max()  # the end was carried across the rope
    assert final[:, 2].max() < 4 * nominal.radius  # back on the table after the release
    # a reset rope (what each demo reuses instead of building again) settles like a fresh one,
    # within the solver's warm-start history (0.5 mm measured after this drag)
    sim.reset(crossing_layout(nominal, 100, loop=0.5))
    assert not sim.grasped().any()
    np.testing.assert_allclose(sim.settle(0.3), rest, atol=1e-3)


def test_a_still_gripper_grasps_the_world_rope_without_flinging_it():
    """A gripper turned about the vertical closes on the rope's middle and stays still: the rope
    stays still too. (With fixed joints, which hold the relative rotation of the bodies' poses at
    build time, the grasp flung the rope at 0.6-3 m/s.)"""
    from core.sim import quat as Q
    from core.sim.scenes import PARK_RIGHT, TOP_DOWN, crossing_layout

    nominal = ROPE_PRESETS["rope_a"]
    sim = WorldRope(crossing_layout(nominal, 100, loop=0.5), world_params(nominal))
    rest = sim.settle(0.3)
    mid = rest[len(rest) // 2]
    yaw = np.array([0.0, 0.0, np.sin(np.pi / 5), np.cos(np.pi / 5)])  # 72 deg about z
    grip = np.concatenate([mid, Q.multiply(yaw, TOP_DOWN)])
    sim.set_grippers(np.concatenate([grip, [1.0], PARK_RIGHT, TOP_DOWN, [1.0]]))
    prev = sim.settle(0.1)
    closed = np.concatenate([grip, [0.0], PARK_RIGHT, TOP_DOWN, [1.0]])
    speeds = []
    for _ in range(15):
        sim.step(closed)
        now = sim.nodes()
        speeds.append(30.0 * float(np.linalg.norm(now - prev, axis=1).max()))
        prev = now
    assert sim.grasped()[0]
    print(f"fastest rope point after the grasp: {max(speeds):.3f} m/s")
    assert max(speeds) < 0.1


def test_a_released_world_rope_comes_to_rest_instead_of_rolling_on():
    """A stiff (calibrated) rope dragged sideways and let go stops within a second. (Without
    rolling resistance VBD's capsules rolled it on at ~15 mm/s, spinning about their axes.)"""
    from core.synth.world import drag_end_scene

    scene = drag_end_scene(
        ROPE_PRESETS["rope_a"],
        "calibrated",
        sideways=0.2,
        frames=60,
        rest_frames=30,
        settle_seconds=0.3,
    )
    nodes = scene.nodes
    speed = 30.0 * np.linalg.norm(nodes[-1] - nodes[-2], axis=1).mean()
    print(f"mean rope speed 1 s after the release: {1000 * speed:.1f} mm/s")
    assert np.linalg.norm(nodes[-1] - nodes[0], axis=1).mean() > 0.03  # it was dragged
    assert speed < 0.003


def test_the_world_rope_does_not_stretch_when_dragged():
    """rope_a dragged 0.25 m sideways by one end: the world rope stays within 1 % of its rest
    length throughout and within 0.2 % after the release. (With 5 VBD iterations over 212
    segments it stretched 3.5 %, 6.8 % near the grip, and stayed 1.1 % long.)"""
    from core.synth.world import drag_end_scene

    scene = drag_end_scene(ROPE_PRESETS["rope_a"], "calibrated")
    length = np.linalg.norm(np.diff(scene.nodes, axis=1), axis=2).sum(axis=1)
    stretch = length / ROPE_PRESETS["rope_a"].length - 1.0
    print(f"stretch: most {100 * stretch.max():.2f} %, at the end {100 * stretch[-1]:.2f} %")
    assert stretch.max() < 0.01
    assert abs(stretch[-1]) < 0.002


def _truth_drift_from_true_start(world, start, poses30):
    from core.fidelity.drift import truth_drift
    from core.fidelity.rope_distance import resample
    from core.sim.playback import playback

    res = execute(start, poses30, world, settle_seconds=0.2)
    nominal = ROPE_PRESETS["rope_a"]
    twin = playback(resample(res.particles[0], 100), poses30, nominal, settle_seconds=0.5)
    return np.asarray(truth_drift(res.particles, twin.particles)["mean_m"])


def test_twin_drifts_from_a_different_world_and_not_from_an_equal_one():
    from core.data.teleop import resample
    from core.synth.knots import KnotLayout
    from core.synth.operator import script_demo

    nominal = ROPE_PRESETS["rope_a"]
    equal = world_params(nominal, model="twin")  # the twin's model at the catalogue values
    rng = np.random.default_rng(3)
    settled = make_settled_layout("loop", equal, rng, seconds=0.5)
    seen = KnotLayout("loop", settled.particles, settled.crossings, nominal.radius)
    op = script_demo(seen, rng, duration_scale=0.45)
    _, poses30 = resample(op.t, op.poses, fps=30)
    same = _truth_drift_from_true_start(equal, settled.particles, poses30)
    differ = replace(
        world_params(nominal),  # Newton's cable, 4x the segments, other physics
        bend_stiffness=3.0 * nominal.bend_stiffness,
        twist_stiffness=3.0 * nominal.twist_stiffness,
        friction=0.5 * nominal.friction,
        mass_per_m=1.2 * nominal.mass_per_m,
        damping=2.0 * nominal.damping,
    )
    other = _truth_drift_from_true_start(differ, settled.particles, poses30)
    print(f"equal world: max {1000 * same.max():.1f} mm; differing: {1000 * other[-1]:.1f} mm")
    assert same.max() < 0.004  # resampling the start, settling it again (3.2 mm at the end)
    assert other[-1] > 0.01 and other[-1] > 4 * same[-1]  # a clear drift by the end


def test_a_calibrated_world_bends_as_its_parameters_say():
    """Newton's cable takes EI / seg as its joint stiffness and realises ~seg^2 / 0.12 of it;
    the calibrated world scales it so that a heavy cantilever of rope_a (0.15 m free) drops as
    the elastica of its EI does, within 30 %, where the solver's world hangs straight down."""
    from core.sim.accuracy import cantilever
    from core.synth.world_rope import world_params_equal

    rope = ROPE_PRESETS["rope_a"]
    calibrated = cantilever(rope, make=_world_face("calibrated"))
    solver = cantilever(rope, make=_world_face("solver"))
    assert calibrated["apparent_bend"] == pytest.approx(rope.bend_stiffness, rel=0.3), calibrated
    assert solver["drop"] > 0.97 * solver["free"], solver  # hangs: realises ~no bending
    with pytest.raises(ValueError, match="bending"):
        world_params_equal(rope, bending="stiff").stiffness_gain()


def test_two_world_grips_pulling_a_rope_taut_slide_along_it():
    """The world's pull-apart probe (core.sim.accuracy.pull_apart: both grips 10 % in from the
    ends, pulled to 5 % past the rope between them): the grips slide outward and hold on, the
    rope stays within 5 mm of each gripper's centre and within 1.2 % of its length (0.4 mm and
    0.7 %; before the slip rule read where the grips want the rope, the ball joints gave 11 mm
    and the rope stretched 1.9 % here, and 4-5 cm in a paper demo's two-hand pull)."""
    from core.sim.accuracy import pull_apart

    r = pull_apart(ROPE_PRESETS["rope_a"].with_(n_particles=40), make=_world_face("solver"))
    print(r)
    assert r["held"] and r["slid"], r
    assert r["grip_gap"] < 0.005, r
    assert r["worst_stretch"] < 0.012, r


def test_world_grips_pulling_a_lying_rope_apart_let_through_only_what_the_pull_takes():
    """Two grips lift a straight lying rope and pull it apart from 32 to 50 cm: the rope between
    the grippers ends within 1 cm of their distance (3 mm; 27 mm when a grip also slid on the
    2-3 % that VBD's cable reads long while merely dragged, benchmarks/world_slip_bench.py)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    from world_slip_bench import pull_apart_slack

    r = pull_apart_slack(0.0, chord=0.5)
    assert r["grasped"], r
    assert -0.005 < r["slack_m"] < 0.01, r


def test_world_grips_pulled_past_the_rope_ends_let_it_slide_out():
    """Both grips on the rope's last segments, pulled 10 cm further apart than the rope is long:
    the rope slides out of the fingers (the grips let go) instead of the slip failing (it raised
    a shape mismatch on synth_0066 when a slid run reached the rope's end)."""
    from core.sim.scenes import pose16, straight_layout

    rope = ROPE_PRESETS["rope_a"]
    pts = straight_layout(rope, 100)
    sim = WorldRope(pts, world_params(rope))
    sim.settle(0.2)
    a, b = pts[0].copy(), pts[-1].copy()
    sim.set_grippers(pose16(a, 0.0, b, 0.0))
    assert sim.grasped().all()
    out = np.array([1.0, 0.0, 0.0])
    for t in range(1, 31):
        s = 0.1 * t / 30
        sim.step(pose16(a - s * out, 0.0, b + s * out, 0.0))
    assert not sim.grasped().any()
    assert np.isfinite(sim.nodes()).all()


def _world_face(bending: str):
    """The world's cable at its own resolution, read out as the probes read a RopeSim."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    from rope_model_bench import CableFace

    return lambda points, params, **kw: CableFace(points, params, 4, bending, **kw)


def test_world_params_round_trip_and_old_files_read_as_the_solver_world():
    from core.synth.world_rope import WorldRopeParams, world_params_equal

    cal = world_params_equal(ROPE_PRESETS["rope_a"], bending="calibrated")
    assert WorldRopeParams.from_dict(cal.to_dict()) == cal
    old = {k: v for k, v in cal.to_dict().items() if k != "bending"}  # before the option
    assert WorldRopeParams.from_dict(old).bending == "solver"
    assert WorldRopeParams.from_dict(old).stiffness_gain() == 1.0
    seg = cal.length / cal.segments
    assert cal.stiffness_gain() == pytest.approx(VBD_BEND_GAIN_M2 / seg**2)
