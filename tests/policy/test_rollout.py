"""Crossing counter and policy rollouts in core.sim (open and closed loop, through the CLI)."""

from __future__ import annotations

import json

import numpy as np
from policy_demos import make_demo
from typer.testing import CliRunner

from app.cli import app
from core.data.revisions import RevisionStore
from core.data.rope_params import ROPE_PRESETS
from core.data.store import Dataset
from core.policy.configuration_act import ACTConfig
from core.policy.rollout import count_crossings, rollout
from core.policy.run import load_run
from core.policy.train import TrainOptions, train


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
    d = make_demo("knot", "test", 24, 0)
    poses = d.poses.astype(np.float64)
    poses[:, [2, 10]] += 0.1  # grippers above the rope, open: the rope stays as it is
    poses[:, [7, 15]] = 1.0
    demo = ds.add_demo("knot", "rope_a", "test", "synthetic", poses)
    pts = _alpha_curve()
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

    res = rollout(run, demo, steps=4, compare_human=False)
    assert res.mode == "open-loop" and res.n_steps == 4
    assert res.particles.shape == (5, 100, 3) and res.crossings_before == 1
    assert res.crossings_after == count_crossings(res.particles[-1])

    res = rollout(run, demo, closed_loop=True, steps=3, compare_human=False)
    assert res.mode == "closed-loop" and res.actions.shape == (3, 16)
    assert res.particles.shape == (4, 100, 3)

    out = tmp_path / "rollout.json"
    r = CliRunner().invoke(
        app, ["rollout", str(run_dir), "knot", "--steps", "2", "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    s = json.loads(out.read_text())
    assert s["crossings_before"] == 1 and s["human_crossings_after_same_steps"] is not None
    assert "crossings 1 ->" in r.output
