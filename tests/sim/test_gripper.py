"""Gripper mesh and grasp selection rule (no simulation)."""

from __future__ import annotations

import numpy as np
import pytest

from core.sim.gripper import GRIPPER_MAX_OPENING, gripper_mesh, is_closed, pick_segments


@pytest.mark.parametrize("openness", [0.0, 0.5, 1.0])
def test_mesh_pad_gap_follows_openness(openness):
    mesh = gripper_mesh(openness)
    fingers = mesh.vertices[mesh.vertices[:, 2] > -0.06]  # above the palm: finger boxes only
    gap = 2 * np.abs(fingers[:, 0]).min()
    assert gap == pytest.approx(openness * GRIPPER_MAX_OPENING, abs=1e-6)
    assert GRIPPER_MAX_OPENING == pytest.approx(0.140)
    assert len(mesh.faces) > 0


def test_pick_segments_nearest_within_capture_radius():
    a = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.015, 0.004, 0]])
    b = a + np.array([0.01, 0, 0])
    picked = pick_segments(np.array([0.015, 0.001, 0]), a, b, 0.02)
    assert picked[0] == 1 and len(picked) == 2 and set(picked) <= {0, 1, 2}
    # a segment of another strand (index 3, not contiguous) is never taken along
    assert 3 not in pick_segments(np.array([0.015, 0.001, 0]), a, b, 0.05)
    assert pick_segments(np.array([0.5, 0.5, 0.5]), a, b, 0.02) == []


def test_closed_threshold():
    assert is_closed(0.0, False) and not is_closed(1.0, False)
    assert is_closed(0.3, True) and not is_closed(0.9, True)
