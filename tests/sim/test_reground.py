"""Re-grounding a playback: the twin re-seeded from an observed rope mid-way, grasps kept."""

from __future__ import annotations

import numpy as np
import pytest

from core.sim.playback import batch_playback, playback
from core.sim.reground import reseed_points
from core.sim.scenes import PARK_RIGHT, pose16, straight_layout


def _lift_end(pts: np.ndarray, frames: int = 24) -> np.ndarray:
    """The left gripper closes on the rope's first end at frame 2 and lifts it."""
    a = pts[0]
    return np.array(
        [
            pose16(a + np.array([0.0, 0.0, 0.004 * t]), 0.0 if t >= 2 else 1.0, PARK_RIGHT, 1.0)
            for t in range(frames)
        ]
    )


def test_reground_reseeds_the_rope_and_keeps_the_grasp(warm_sim, rope_a):
    pts = straight_layout(rope_a, 40)
    traj = _lift_end(pts)
    plain = playback(pts, traj, rope_a, settle_seconds=0.1)
    f = 10
    seen = plain.particles[f].astype(np.float64) + np.array([0.0, 0.015, 0.0])  # 15 mm aside
    res = playback(pts, traj, rope_a, settle_seconds=0.1, reground={f: seen[::-1]})
    np.testing.assert_array_equal(res.particles[:f], plain.particles[:f])
    # the twin at f is the given rope after its settle, in the twin's own order (the given rope
    # is 0.5 % longer than rest: the re-seed keeps the rest length, centred)
    err = np.linalg.norm(res.particles[f] - seen, axis=1)
    assert err.mean() < 2.5e-3, err.mean()
    assert np.linalg.norm(plain.particles[f] - seen, axis=1).mean() > 0.014
    # without the settle the twin's state is exactly the given rope as re-seeded
    exact = playback(pts, traj, rope_a, settle_seconds=0.1, reground={f: seen}, reground_settle=0)
    start = reseed_points(seen, rope_a, len(seen))
    np.testing.assert_allclose(exact.particles[f], start, atol=2e-4)
    # every grasp is kept: the left gripper holds the rope from frame 2 to the end, and the
    # held end rises with it after the re-seed
    assert res.grasped[:, 0].tolist() == plain.grasped[:, 0].tolist()
    assert res.grasped[f:, 0].all() and not res.grasped[:, 1].any()
    assert res.particles[-1, 0, 2] - res.particles[f, 0, 2] > 0.03
    tcp = res.gripper_poses[-1, 0, :3]
    assert np.linalg.norm(res.particles[-1, :3] - tcp, axis=1).min() < 0.02


def test_reground_bad_input(warm_sim, rope_a):
    pts = straight_layout(rope_a, 40)
    traj = _lift_end(pts, 6)
    with pytest.raises(ValueError, match="outside"):
        playback(pts, traj, rope_a, reground={6: pts})
    with pytest.raises(ValueError, match="outside"):
        playback(pts, traj, rope_a, reground={0: pts})
    bad = pts.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        playback(pts, traj, rope_a, reground={3: bad})
    with pytest.raises(ValueError, match="reground maps"):
        batch_playback([pts, pts], [traj, traj], rope_a, device="cpu", reground=[{3: pts}])


def _line(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    return np.linspace(a, b, n)


def test_a_reseed_runs_the_way_the_grips_say_where_the_ends_mislead():
    """The twin's rope runs +x from x = -0.4, but the observed one runs -x from x = 0.08 (the
    twin drifted): its ends lie nearer the twin's reversed, while the point 30 % along both
    lies where a gripper let go of it. The grip decides; without one the ends do."""
    from core.sim.reground import same_direction

    z = 0.005
    twin = _line(np.array([-0.4, 0.0, z]), np.array([0.4, 0.0, z]), 40)
    seen = _line(np.array([0.08, 0.0, z]), np.array([-0.72, 0.0, z]), 40)
    let_go = (np.array([-0.16, 0.0, 0.02]), 0.3)
    np.testing.assert_array_equal(same_direction(twin, seen, [let_go]), seen)
    np.testing.assert_array_equal(same_direction(twin, seen), seen[::-1])
    np.testing.assert_array_equal(same_direction(twin, seen[::-1], [let_go]), seen)
    # a grip at the rope's middle tells nothing: the ends decide
    middle = (np.array([-0.24, 0.0, 0.02]), 0.5)
    np.testing.assert_array_equal(same_direction(twin, seen, [middle]), seen[::-1])


def test_a_grip_over_two_strands_takes_the_one_that_fits():
    """Two strands lie under a lifted gripper that let go 60 % along the rope, the nearer one
    20 % along: the grip still says "forward" (the strand at 60 % fits that way, none fits the
    other), where the ends, and the nearest strand alone, would lay the re-seed backwards."""
    from core.data.polyline import resample_polyline
    from core.sim.reground import same_direction

    z = 0.005
    corners = [(-0.2, 0.0), (0.1, 0.0), (0.1, 0.1), (0.012, 0.1), (0.012, -0.392)]
    seen = resample_polyline(np.array([[x, y, z] for x, y in corners]), 197)
    drifted = _line(np.array([0.0, -0.4, z]), np.array([-0.2, 0.02, z]), 40)
    let_go = (np.array([0.0, 0.0, 0.04]), 0.6)
    np.testing.assert_array_equal(same_direction(drifted, seen, [let_go]), seen)
    np.testing.assert_array_equal(same_direction(drifted, seen), seen[::-1])


def test_playback_reseeds_in_the_direction_of_the_last_release(warm_sim, rope_a):
    """A gripper takes the rope 30 % along, lifts it 2 cm, puts it back and lets go; the re-seed
    at frame 16 comes the way the release says (its first point where the observed rope's is)."""
    pts = straight_layout(rope_a, 40)
    at = pts[0] + 0.3 * (pts[-1] - pts[0])
    traj = []
    for t in range(20):
        up = 0.02 * np.sin(np.pi * min(t, 12) / 12) if t >= 2 else 0.0
        closed = 2 <= t < 12
        traj.append(pose16(at + np.array([0.0, 0.0, up]), 0.0 if closed else 1.0, PARK_RIGHT, 1.0))
    z = rope_a.radius
    seen = _line(np.array([at[0] + 0.24, 0.0, z]), np.array([at[0] - 0.56, 0.0, z]), 40)
    res = playback(pts, np.array(traj), rope_a, settle_seconds=0.1, reground={16: seen})
    assert res.grasped[5, 0] and not res.grasped[14:, 0].any()
    assert np.linalg.norm(res.particles[16, 0] - seen[0]) < 0.01, res.particles[16, [0, -1]]


def test_a_rope_seen_without_one_end_is_completed_from_the_twin_not_centred(rope_a):
    """The observed rope lacks its first 10 cm (hidden): laid along the twin where it matches,
    its missing end is the twin's, and every point keeps its place along the rope (centred, each
    would sit 5 cm off along it)."""
    from core.sim.reground import complete_from_twin

    z = rope_a.radius
    twin = _line(np.array([-0.4, 0.0, z]), np.array([0.4, 0.0, z]), 81)
    truth = twin + np.array([0.0, 0.005, 0.0])
    seen = truth[10:]  # 0.7 m of it
    whole = reseed_points(complete_from_twin(seen, twin, rope_a.length), rope_a, 81)
    assert np.linalg.norm(whole - truth, axis=1).max() < 1e-3
    centred = reseed_points(seen, rope_a, 81)
    assert np.linalg.norm(centred - truth, axis=1).mean() > 0.045
    np.testing.assert_array_equal(complete_from_twin(truth, twin, rope_a.length), truth)
