"""Closed-loop evaluation over a split: the human's own actions through the loop replay the
playback; a policy's rope is what the twin makes of exactly its ensembled actions."""

from __future__ import annotations

import json

import numpy as np
import pytest
from policy_demos import make_demo
from typer.testing import CliRunner

from app.cli import app
from core.closed_loop import closed_loop, evaluate_closed_loop, human_actor, policy_actor
from core.data.revisions import RevisionStore
from core.data.rope_params import ROPE_PRESETS
from core.data.store import Dataset
from core.policy.configuration_act import ACTConfig
from core.policy.dataset import load_demo_arrays
from core.policy.ensembling import TemporalEnsembler
from core.policy.rollout import count_crossings, executable
from core.policy.run import load_run
from core.policy.train import TrainOptions, train
from core.sim.playback import playback
from core.sim.scenes import PARK_LEFT, PARK_RIGHT, pose16

N_FRAMES = 16
# the fixture's playbacks are made here, not by `ropetwin process` (no provenance recorded)
pytestmark = pytest.mark.filterwarnings("ignore:.*derived playback is from revision")


def _alpha_curve(n: int = 100, shift: float = 0.0) -> np.ndarray:
    t = np.linspace(-1.6, 1.6, n)
    pts = np.stack([0.12 * (t**2 - 1) + shift, 0.1 * (t**3 - t), np.full_like(t, 0.006)], 1)
    pts[np.abs(t) < 0.3, 2] += 0.012  # the over-strand
    return pts


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Two test demos: the human grasps the rope's first end at frame 1 and drags it away."""
    root = tmp_path_factory.mktemp("cl") / "ds"
    params = ROPE_PRESETS["rope_a"]
    ds = Dataset.create(root, ropes={"rope_a": params})
    for i, (shift, speed) in enumerate(((0.0, 0.006), (0.03, 0.009))):
        pts = _alpha_curve(shift=shift)
        end = playback(pts, pose16(PARK_LEFT, 1.0, PARK_RIGHT, 1.0)[None], params).particles[0, 0]
        poses = np.array(
            [
                pose16(end + [-speed * t, 0.0, 0.004 * t], 1.0 if t == 0 else 0.0, PARK_RIGHT, 1.0)
                for t in range(N_FRAMES)
            ]
        )
        demo = ds.add_demo(f"knot{i}", "rope_a", "test", "synthetic", poses)
        RevisionStore(demo.path).append(None, "test", [], pts, [], pts)
        playback(pts, poses, params).save(demo.derived_dir / "playback.npz")
    train_demos = [make_demo(f"d{i}", "train", 30, i) for i in range(2)]
    run_dir = root / "runs" / "tiny"
    train(
        ACTConfig.tiny("particles"),
        train_demos,
        train_demos[:1],
        run_dir,
        TrainOptions(steps=2, eval_every=2, progress=False),
    )
    return ds, run_dir


def test_human_actions_replay_the_playback_and_the_policy_drives_its_own(world):
    ds, run_dir = world
    demos = load_demo_arrays(ds.path, ["test"], particles=True, start_states=True)
    k = ACTConfig.tiny("particles").chunk_size

    human = closed_loop(human_actor(demos, k), demos, k)
    for r, d in zip(human, demos, strict=True):
        assert r.n_steps == N_FRAMES - 1
        np.testing.assert_allclose(r.actions, executable(d.poses[1:]), atol=1e-9)
        assert r.final_distance_mm < 0.05  # the same twin, the same actions: the playback
        assert r.crossings_end == count_crossings(d.particles[-1])
        assert r.knot_undone == (count_crossings(d.particles[-1]) == 0)
        assert r.crossings_start == count_crossings(d.particles[0]) == 1

    run = load_run(run_dir)
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    act = policy_actor(run)

    def recording(proprio, particles, observe):
        seen.append((proprio.copy(), particles.copy()))
        return act(proprio, particles, observe)

    mine = closed_loop(recording, demos, k)
    assert len(seen) == N_FRAMES - 1
    # the executed actions are the policy's chunks, ensembled; the twin replays them exactly
    for w, d in enumerate(demos):
        ens, executed = TemporalEnsembler(k), []
        for proprio, particles in seen:
            chunk = act(proprio, particles, None)[w]
            executed.append(executable(ens.update(chunk)))
        np.testing.assert_allclose(seen[1][0][w], executed[0], atol=1e-12)  # proprio = last action
        np.testing.assert_allclose(mine[w].actions, executed, atol=1e-12)
        replay = playback(d.start_particles, np.concatenate([d.poses[:1], executed]), _p(d))
        np.testing.assert_allclose(mine[w].final_particles, replay.particles[-1], atol=1e-5)
        # the tiny policy never grasps: its rope stays where the human's was dragged from
        assert mine[w].final_distance_mm > 5.0


def _p(d):
    from core.data.rope_params import RopeParams

    return RopeParams.from_dict(d.rope_params)


def test_cli_closed_loop_from_the_folder_and_the_npz(world, tmp_path):
    ds, run_dir = world
    r = CliRunner().invoke(app, ["eval", str(run_dir), str(ds.path), "--closed-loop"])
    assert r.exit_code == 0, r.output
    out = json.loads((run_dir / "closed_loop.json").read_text())
    assert out["variant"] == "particles" and out["n_demos"] == 2
    assert "knot undone" in r.output and f"{out['knot_undone_rate']:.0%}" in r.output
    assert out["human_replay"]["final_distance_to_human_mm"]["mean"] < 0.05
    assert out["final_distance_to_human_mm"]["mean"] > 5.0
    assert [d["demo"] for d in out["per_demo"]] == ["knot0", "knot1"]
    npz = tmp_path / "a.npz"
    r = CliRunner().invoke(app, ["policy-arrays", str(ds.path), str(npz), "--splits", "test"])
    assert r.exit_code == 0, r.output
    again = evaluate_closed_loop(run_dir, npz, "test", human=False, write=False)
    for a, b in zip(again["per_demo"], out["per_demo"], strict=True):
        assert a["final_distance_to_human_mm"] == pytest.approx(
            b["final_distance_to_human_mm"], abs=1e-6
        )
