"""Crossing counter and policy rollouts in core.sim (open and closed loop, through the CLI):
the rollout executes exactly the policy's actions, and the rope is what the sim makes of them."""

from __future__ import annotations

import json

import numpy as np
from policy_demos import make_demo
from typer.testing import CliRunner

from app.cli import app
from core.data.revisions import RevisionStore
from core.data.rope_params import ROPE_PRESETS
from core.data.store import Dataset
from core.perception.derived import initial_particles
from core.policy.configuration_act import ACTConfig
from core.policy.ensembling import TemporalEnsembler
from core.policy.rollout import count_crossings, executable, rollout
from core.policy.run import load_run, predict_chunk, predict_from_arrays
from core.policy.train import TrainOptions, train
from core.sim.playback import playback
from core.sim.scenes import PARK_LEFT, PARK_RIGHT, pose16


def _alpha_curve(n: int = 100) -> np.ndarray:
    """A chain that crosses itself once when seen from above."""
    t = np.linspace(-1.6, 1.6, n)
    pts = np.stack([0.12 * (t**2 - 1), 0.1 * (t**3 - t), np.full_like(t, 0.006)], 1)
    pts[np.abs(t) < 0.3, 2] += 0.012  # lift the over-strand
    return pts


def test_count_crossings():
    assert count_crossings(_alpha_curve()) == 1
    line = np.stack([np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)], 1)
    assert count_crossings(line) == 0
    # a helix seen from above: each full turn after the first crosses the earlier ones
    s = np.linspace(0, 2 * 2 * np.pi, 200)
    spiral = np.stack([np.cos(s) + 0.05 * s, np.sin(s), 0.01 * s], 1)
    assert count_crossings(spiral) >= 1
    # heights do not matter (top-down diagram), adjacent segments never count
    lifted = _alpha_curve()
    lifted[:, 2] = np.linspace(0, 1, 100)
    assert count_crossings(lifted) == 1


def test_rollout_open_and_closed_loop(tmp_path):
    ds = Dataset.create(tmp_path / "ds", ropes={"rope_a": ROPE_PRESETS["rope_a"]})
    pts = _alpha_curve()
    # The human grasps the rope's first end at frame 1 and pulls it away; the tiny policy's
    # grippers stay ~5 cm above the table (where its training poses are), so whether the
    # rope moves tells the policy's actions from the human's.
    params = ROPE_PRESETS["rope_a"]
    end = playback(pts, pose16(PARK_LEFT, 1.0, PARK_RIGHT, 1.0)[None], params).particles[0, 0]
    poses = np.array(
        [
            pose16(end + [-0.004 * t, 0.0, 0.003 * t], 1.0 if t == 0 else 0.0, PARK_RIGHT, 1.0)
            for t in range(24)
        ]
    )
    demo = ds.add_demo("knot", "rope_a", "test", "synthetic", poses)
    RevisionStore(demo.path).append(None, "test", [], pts, [], pts)
    train_demos = [make_demo(f"d{i}", "train", 30, i) for i in range(2)]
    run_dir = tmp_path / "ds" / "runs" / "tiny"
    train(
        ACTConfig.tiny("particles"),
        train_demos,
        train_demos[:1],
        run_dir,
        TrainOptions(steps=2, eval_every=2, progress=False),
    )
    run = load_run(run_dir)
    start = np.asarray(initial_particles(demo), np.float64)

    # Open loop: the policy's chunk from frame 0, executed in the sim from the demo's rope.
    res = rollout(run, demo, steps=4, compare_human=True)
    chunk = executable(predict_chunk(run, demo, 0))
    assert res.mode == "open-loop" and res.n_steps == 4
    np.testing.assert_allclose(res.actions, chunk[:4], atol=1e-12)
    sim = playback(start, np.concatenate([poses[:1], chunk[:4]]), params)
    np.testing.assert_array_equal(res.particles, sim.particles)  # the CPU sim is deterministic
    assert res.crossings_before == 1  # the alpha curve's one crossing, settled
    assert res.crossings_after == count_crossings(sim.particles[-1])
    human = playback(start, poses[:5], params)
    assert np.abs(human.particles[-1] - sim.particles[-1]).max() > 0.005  # they differ
    assert res.human_crossings_after == count_crossings(human.particles[-1])

    # Closed loop: each step the policy sees the simulated rope and the last executed action;
    # the executed actions replayed on the same start give the same rope.
    res = rollout(run, demo, closed_loop=True, steps=3, compare_human=False)
    assert res.mode == "closed-loop" and res.actions.shape == (3, 16)
    ens = TemporalEnsembler(run.config.chunk_size)
    proprio = poses[0]
    for i in range(3):
        seen = predict_from_arrays(run, proprio, particles=res.particles[i])
        np.testing.assert_allclose(res.actions[i], executable(ens.update(seen)), atol=1e-9)
        proprio = res.actions[i]
    replay = playback(start, np.concatenate([poses[:1], res.actions]), params)
    np.testing.assert_array_equal(res.particles, replay.particles)
    assert res.human_crossings_after is None

    out = tmp_path / "rollout.json"
    r = CliRunner().invoke(
        app, ["rollout", str(run_dir), "knot", "--steps", "2", "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    s = json.loads(out.read_text())
    assert s["mode"] == "open-loop" and s["n_steps"] == 2
    human = playback(start, poses[:3], params)
    assert s["crossings_before"] == 1
    assert s["human_crossings_after_same_steps"] == count_crossings(human.particles[-1])
    assert f"crossings 1 -> {s['crossings_after']}" in r.output
    out = tmp_path / "closed.json"
    args = ["rollout", str(run_dir), "knot", "--closed-loop", "--steps", "2", "--out", str(out)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    s = json.loads(out.read_text())
    assert s["mode"] == "closed-loop" and s["n_steps"] == 2 and s["crossings_before"] == 1
