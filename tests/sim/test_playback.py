"""Playback on real Newton (CPU): determinism, result files, bad-input errors, batches."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from core.sim.playback import PlaybackResult, batch_playback, playback
from core.sim.rope import RopeSim
from core.sim.scenes import PARK_RIGHT, pose16, straight_layout


def _trajectory(pts: np.ndarray, frames: int = 20) -> np.ndarray:
    a = pts[0]
    return np.array(
        [
            pose16(
                a + np.array([0.0, 0.004 * t, 0.003 * t]), 0.0 if t >= 2 else 1.0, PARK_RIGHT, 1.0
            )
            for t in range(frames)
        ]
    )


def test_same_inputs_same_trajectory(warm_sim, rope_a, tmp_path):
    pts = straight_layout(rope_a, 40)
    traj = _trajectory(pts)
    r1 = playback(pts, traj, rope_a, settle_seconds=0.1)
    r2 = playback(pts, traj, rope_a, settle_seconds=0.1)
    assert r1.particles.shape == (20, 40, 3) and r1.particles.dtype == np.float32
    assert r1.gripper_poses.shape == (20, 2, 7) and r1.openness.shape == (20, 2)
    # particles[t] is the rope with the grippers at poses[t]: the left one closes at frame 2
    assert r1.grasped[:, 0].tolist() == [t >= 2 for t in range(20)]
    assert not r1.grasped[:, 1].any()
    np.testing.assert_array_equal(r1.particles, r2.particles)
    # the grasped end was lifted, so the trajectory is not trivially constant
    assert r1.particles[-1, 0, 2] - r1.particles[0, 0, 2] > 0.04
    path = tmp_path / "pb.npz"
    r1.save(path)
    back = PlaybackResult.load(path)
    np.testing.assert_array_equal(back.particles, r1.particles)
    np.testing.assert_array_equal(back.grasped, r1.grasped)


def test_bad_inputs_raise_clear_errors(warm_sim, rope_a):
    pts = straight_layout(rope_a, 40)
    traj = _trajectory(pts, 3)
    bad = pts.copy()
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        playback(bad, traj, rope_a)
    with pytest.raises(ValueError, match="at least 3"):
        playback(pts[:2], traj, rope_a)
    with pytest.raises(ValueError, match=r"\(T, 16\)"):
        playback(pts, traj[:, :14], rope_a)
    with pytest.raises(ValueError, match="16 values"):
        RopeSim(pts, rope_a, "cpu", use_graph=False).step(np.zeros(8))


def test_unnormalised_quaternions_are_normalised_with_a_warning(warm_sim, rope_a):
    pts = straight_layout(rope_a, 40)
    traj = _trajectory(pts, 4)
    traj[:, 3:7] *= 3.0
    with pytest.warns(UserWarning, match="normalising"):
        res = playback(pts, traj, rope_a, settle_seconds=0.0)
    q = res.gripper_poses[:, 0, 3:]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)


def test_batch_matches_single_playback(warm_sim, rope_a):
    pts = straight_layout(rope_a, 40)
    other = straight_layout(rope_a, 40, y=0.1)
    traj = _trajectory(pts, 12)
    traj2 = _trajectory(other, 8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        batch = batch_playback(
            [pts, other], [traj, traj2], rope_a, device="cpu", settle_seconds=0.1
        )
    assert len(batch) == 2 and len(batch[0]) == 12 and len(batch[1]) == 8
    for res, start, poses in zip(batch, (pts, other), (traj, traj2), strict=True):
        single = playback(start, poses, rope_a, settle_seconds=0.1)
        np.testing.assert_allclose(res.particles, single.particles, atol=1e-4)
        np.testing.assert_array_equal(res.grasped, single.grasped)
        np.testing.assert_allclose(res.gripper_poses, single.gripper_poses, atol=1e-6)
        assert res.grasped[-1, 0]


def test_warm_sim_reset_plays_exactly_as_a_new_one(warm_sim, rope_a):
    """A sim reused for another start (RopeSim.reset, the playback pool) gives the same frames,
    bit for bit, as one built for that start; a reset to its own start replays itself."""
    from core.sim import playback as pb
    from core.sim.scenes import crossing_layout

    first = crossing_layout(rope_a, 40)
    other = straight_layout(rope_a, 40, y=0.05)
    traj = _trajectory(other, 16)
    pb._warm.clear()
    playback(first, _trajectory(first, 10), rope_a, settle_seconds=0.1)  # leaves a warm sim
    (sim,) = next(iter(pb._warm.values()))
    warm = playback(other, traj, rope_a, settle_seconds=0.1)
    assert next(iter(pb._warm.values())) == [sim], "the warm sim was not reused"
    cold = playback(other, traj, rope_a, settle_seconds=0.1, reuse=False)
    np.testing.assert_array_equal(warm.particles, cold.particles)
    np.testing.assert_array_equal(warm.grasped, cold.grasped)
    np.testing.assert_array_equal(warm.gripper_poses, cold.gripper_poses)
    assert warm.grasped[-1, 0] and warm.particles[-1, 0, 2] > warm.particles[0, 0, 2] + 0.03
    fresh = RopeSim(other, rope_a, "cpu")
    start = fresh.particles()
    fresh.settle(0.2)
    fresh.reset()
    np.testing.assert_array_equal(fresh.particles(), start)
    with pytest.raises(ValueError, match="reset needs"):
        fresh.reset(other[:10])


def test_frames_so_far_are_handed_on_while_it_plays(warm_sim, rope_a):
    """`on_frames` gets frame 0, then every `frames_every` frames; each hand-over equals the
    finished playback on its frames, and none is handed the last frame (that is the result)."""
    pts = straight_layout(rope_a, 40)
    traj = _trajectory(pts, 25)
    seen: list[PlaybackResult] = []

    def keep(part: PlaybackResult) -> None:
        assert not part.particles.flags.writeable
        seen.append(PlaybackResult(*(np.array(a) for a in vars(part).values())))

    res = playback(pts, traj, rope_a, settle_seconds=0.1, on_frames=keep, frames_every=10)
    assert [len(p) for p in seen] == [1, 11, 21]
    for part in seen:
        n = len(part)
        np.testing.assert_array_equal(part.particles, res.particles[:n])
        np.testing.assert_array_equal(part.gripper_poses, res.gripper_poses[:n])
        np.testing.assert_array_equal(part.openness, res.openness[:n])
        np.testing.assert_array_equal(part.grasped, res.grasped[:n])
    assert seen[-1].grasped[-1, 0], "the partial frames are the moving rope's, not a copy of 0"
    batch: list[list[int]] = []
    batch_playback(
        [pts, pts],
        [traj, traj[:8]],
        rope_a,
        device="cpu",
        settle_seconds=0.1,
        on_frames=lambda parts: batch.append([len(p) for p in parts]),
        frames_every=5,
    )
    assert batch == [[1, 1], [6, 6], [11, 8], [16, 8], [21, 8]]  # the short one stops at its end
    with pytest.raises(ValueError, match="frames_every"):
        playback(pts, traj, rope_a, on_frames=keep, frames_every=0)


def test_warm_up_keeps_a_sim_that_the_next_playback_takes(warm_sim, rope_a):
    from core.sim import playback as pb
    from core.sim.playback import warm_up

    pb._warm.clear()
    assert warm_up(40, rope_a) is True
    assert warm_up(40, rope_a) is False, "a second warm-up of the same rope built another sim"
    (sim,) = next(iter(pb._warm.values()))
    pts = straight_layout(rope_a, 40, y=0.05)
    playback(pts, _trajectory(pts, 6), rope_a, settle_seconds=0.1)
    assert next(iter(pb._warm.values())) == [sim], "the playback built its own sim"


def test_a_rope_launched_off_the_table_is_a_divergence_not_a_result(warm_sim):
    """Perception's start of one paper-preset demo (synth_0006 of sessions/paper_fidelity:
    strands 3 mm apart, dipping into the table) was launched by the twin to 18 m by frame 0
    and came back as a playback. No playback may return a particle FLEW_AWAY_M from its start:
    it raises SimulationDiverged (frame 0: the start did not settle) instead."""
    from pathlib import Path

    from core.data.rope_params import ROPE_PRESETS
    from core.sim.playback import FLEW_AWAY_M, SimulationDiverged

    start = np.load(Path(__file__).parent / "data" / "perceived_start_launched.npy")
    still = np.tile(pose16(np.array([-0.6, 0.0, 0.5]), 1.0, PARK_RIGHT, 1.0), (3, 1))
    try:
        res = playback(start, still, ROPE_PRESETS["rope_a"])
    except SimulationDiverged as exc:
        assert exc.frame == 0 and exc.ropes == [0] and "did not settle" in str(exc)
    else:  # a twin that keeps this start on the table is welcome; it must stay there
        far = np.linalg.norm(res.particles - start.mean(axis=0), axis=-1).max()
        assert far < FLEW_AWAY_M, far


def test_a_ropes_playback_does_not_depend_on_its_batch_neighbours(warm_sim, rope_a):
    """System identification scores candidate parameters side by side in one batch: a rope's
    playback must be the same whatever parameters the other worlds have (the table's friction
    was once the batch's mean)."""
    pts = straight_layout(rope_a, 40)
    a = pts[0]
    drag = np.array(
        [
            pose16(a + np.array([0.0, 0.008 * t, 0.0]), 0.0 if t >= 2 else 1.0, PARK_RIGHT, 1.0)
            for t in range(20)
        ]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        same, sticky = (
            batch_playback(
                [pts, pts],
                [drag, drag],
                [rope_a, rope_a.with_(**other)],
                device="cpu",
                settle_seconds=0.1,
            )[0]
            for other in ({"damping": rope_a.damping * 1.01}, {"friction": 3 * rope_a.friction})
        )
    np.testing.assert_array_equal(same.particles, sticky.particles)
