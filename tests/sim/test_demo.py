"""The `ropetwin sim-demo` scene: every check passes and a Rerun recording is written."""

from __future__ import annotations

import warnings

import pytest

pytestmark = pytest.mark.slow


def test_demo_checks_pass_and_recording_is_written(warm_sim, tmp_path):
    from app.cli.sim import write_recording
    from core.sim.demo import run_demo

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = run_demo(seconds=1.5, n=40)
    failed = [(c.name, c.value) for c in result.checks if not c.passed]
    assert not failed, failed
    assert result.particles.shape[1:] == (40, 3)
    assert len(result.particles) == len(result.poses) == len(result.grasped)
    out = tmp_path / "demo.rrd"
    write_recording(result, out)
    assert out.stat().st_size > 10_000
