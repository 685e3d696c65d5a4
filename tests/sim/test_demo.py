"""The `ropetwin sim-demo` scene, graded here from its frames (not by the demo's own checks),
and the CLI's recording read back with rerun's reader."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from tests.rrd_reader import by_frame, read_rrd

pytestmark = pytest.mark.slow

SECONDS, N = 1.5, 40


def crossings_from_above(p: np.ndarray) -> list[bool]:
    """For each crossing of the chain seen from above (pairs of non-adjacent segments whose xy
    projections intersect), whether the later strand is the upper one there."""
    p = np.asarray(p, dtype=np.float64)
    out = []
    for i in range(len(p) - 1):
        for j in range(i + 2, len(p) - 1):
            a, b, c, d = p[i], p[i + 1], p[j], p[j + 1]
            m = np.array([b[:2] - a[:2], c[:2] - d[:2]]).T
            if abs(np.linalg.det(m)) < 1e-12:
                continue
            s, t = np.linalg.solve(m, c[:2] - a[:2])
            if 0 < s < 1 and 0 < t < 1:
                out.append(bool(c[2] + t * (d[2] - c[2]) > a[2] + s * (b[2] - a[2])))
    return out


def min_strand_gap(p: np.ndarray, radius: float) -> float:
    """Closest approach of two stretches of the centreline more than 6 radii apart along it."""
    p = np.asarray(p, dtype=np.float64)
    f = np.linspace(0, 1, 8, endpoint=False)
    dense = (p[:-1, None] + (p[1:] - p[:-1])[:, None] * f[:, None]).reshape(-1, 3)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    gap = np.linalg.norm(dense[:, None] - dense[None], axis=2)
    return float(gap[np.abs(s[:, None] - s[None]) > 6 * radius].min())


@pytest.fixture(scope="module")
def demo(warm_sim):
    from core.sim.demo import run_demo

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run_demo(seconds=SECONDS, n=N)


def test_demo_physics_graded_from_its_frames(demo) -> None:
    """What the demo claims, measured on its particles and gripper commands."""
    from core.sim.scenes import crossing_layout

    params, p, poses = demo.params, demo.particles.astype(np.float64), demo.poses
    r = params.radius
    assert p.shape == (len(poses), N, 3) and len(demo.grasped) == len(poses)
    laid = crossings_from_above(crossing_layout(params, N, loop=0.5))
    assert laid == [True], laid  # one crossing, the later strand on top
    assert crossings_from_above(p[0]) == laid  # settling kept it
    closed = np.flatnonzero(poses[:, 7] < 0.5)  # frames the left gripper is commanded shut
    assert len(closed) > 20
    follow = np.linalg.norm(p[closed, 0] - poses[closed, :3], axis=1)
    assert follow.max() < 0.005, f"the held end lagged {1000 * follow.max():.1f} mm"
    assert p[closed, 0, 2].max() > p[0, 0, 2] + 0.02  # it was lifted, not slid along the table
    gaps = [min_strand_gap(q, r) for q in p]
    assert min(gaps) >= 1.9 * r, f"strands came to {min(gaps) / r:.2f} r"
    lengths = np.linalg.norm(np.diff(p, axis=1), axis=2).sum(axis=1)
    stretch = np.abs(lengths / params.length - 1).max()
    assert stretch < 0.015, f"length changed by {100 * stretch:.2f} %"
    assert poses[-1, 7] == 1.0 and p[-1, :, 2].max() < 4 * r  # released, back on the table
    assert p[-1, :, 2].min() > 0.5 * r
    assert p[-1, 0, 1] > p[0, :, 1].max()  # the dragged end ended across the rope


def test_sim_demo_cli_prints_passing_checks_and_records_the_frames(demo, tmp_path: Path) -> None:
    """`python -m app sim-demo` exits 0 with every check passing, and its recording holds the
    frames run_demo computes (the CPU sim is deterministic): the rope and the left gripper."""
    out = tmp_path / "demo.rrd"
    cmd = [
        sys.executable,
        "-m",
        "app",
        "sim-demo",
        "-s",
        str(SECONDS),
        "-n",
        str(N),
        "-o",
        str(out),
    ]
    env = {**os.environ, "COLUMNS": "200"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    rows = [ln for ln in proc.stdout.splitlines() if re.search(r"\b(pass|FAIL)\b", ln)]
    assert len(rows) == len(demo.checks) and not any("FAIL" in ln for ln in rows), proc.stdout
    rec = read_rrd(out)
    strips = by_frame(rec["/world/rope"], "LineStrips3D:strips")
    rope = np.array([s[0] for s in strips])
    assert rope.shape == demo.particles.shape
    np.testing.assert_allclose(rope, demo.particles, atol=1e-6)
    left = np.array(by_frame(rec["/world/left_gripper"], "Transform3D:translation"))[:, 0]
    np.testing.assert_allclose(left, demo.poses[:, :3], atol=1e-6)
