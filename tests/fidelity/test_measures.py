"""Drift measures on constructed cases: known offsets, reversed ropes, rendered frames."""

from __future__ import annotations

import numpy as np
import pytest

from core.fidelity.rope_distance import (
    crossing_fractions,
    overunder_sequence,
    rope_distance,
    sequences_agree,
)
from core.fidelity.wrist import (
    PinholeView,
    chamfer_px,
    learn_colour_model,
    mask_iou,
    project_rope,
    segment_rope,
)

RADIUS = 0.005


def _arc(n: int = 100) -> np.ndarray:
    t = np.linspace(0.0, np.pi, n)
    return np.stack([0.3 * np.cos(t), 0.15 * np.sin(t), np.full(n, RADIUS)], axis=1)


def _loop(n: int = 200) -> np.ndarray:
    """A rope with one crossing: the later strand passes over the earlier one."""
    u = np.linspace(0.0, 1.0, n)
    x = 0.3 * (u - 0.5) + 0.08 * np.sin(2 * np.pi * u)
    y = 0.08 * (1 - np.cos(2 * np.pi * u))
    z = np.full(n, RADIUS)
    z[u > 0.5] += 0.4 * RADIUS * np.exp(-(((u[u > 0.5] - 0.6) / 0.1) ** 2)) * 5
    return np.stack([x, y, z], axis=1)


def test_known_offset_gives_known_distance():
    rope = _arc()
    shifted = rope + np.array([0.0, 0.007, 0.0])
    d = rope_distance(rope, shifted)
    assert d.mean == pytest.approx(0.007, abs=1e-9) and d.max == pytest.approx(0.007, abs=1e-9)
    assert not d.reversed
    # perceived from the other end, at another resolution: still the same 7 mm
    d = rope_distance(rope, shifted[::-1][::3].copy())
    assert d.reversed and d.mean == pytest.approx(0.007, abs=3e-4)
    assert not rope_distance(rope, shifted[::-1], allow_reverse=False).mean < 0.05


def test_overunder_sequence_and_direction():
    rope = _loop()
    cross = crossing_fractions(rope)
    assert len(cross) == 1
    seq = overunder_sequence(cross)
    assert seq == "UO"  # the earlier strand is met first and lies under
    flipped = overunder_sequence(crossing_fractions(rope[::-1].copy()))
    assert flipped == "OU"  # walked from the other end, the upper strand comes first
    assert sequences_agree(flipped, seq, reversed_=True)
    assert not sequences_agree(flipped, seq, reversed_=False)
    lowered = rope.copy()
    lowered[100:, 2] = RADIUS
    lowered[:100, 2] += 3 * RADIUS * np.exp(-(((np.arange(100) - 40) / 15.0) ** 2))
    assert overunder_sequence(crossing_fractions(lowered)) == "OU"


def _look_down(height: float = 0.5, size: int = 96) -> PinholeView:
    f = 120.0
    K = np.array([[f, 0.0, size / 2], [0.0, f, size / 2], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = [0.0, 0.07, height]
    return PinholeView(K, T, size, size)


def _render(view: PinholeView, rope: np.ndarray, grippers=None):
    from core.synth.render import Camera, render_views, rope_scene_mesh, table_mesh
    from core.synth.wrist import gripper_meshes

    scene = [table_mesh(), rope_scene_mesh(rope, RADIUS, (0.85, 0.2, 0.15))]
    if grippers is not None:
        scene += gripper_meshes(*grippers)
    cam = Camera("c", view.width, view.height, view.K, view.T_world_cam)
    rgb, _, mask = render_views(scene, [cam], np.random.default_rng(0))["c"]
    return rgb, mask


def test_rendered_rope_matches_its_own_projection():
    view = _look_down()
    rope = _arc()
    rgb, truth = _render(view, rope)
    proj, _ = project_rope(view, rope, RADIUS)
    assert mask_iou(proj, truth) > 0.9  # the renderer's 12-sided tube vs a round one
    assert chamfer_px(proj, truth) < 0.5
    # the weightless segmenter, taught on this image, finds the same pixels
    model = learn_colour_model([rgb], [proj])
    seen = segment_rope(rgb, model)
    assert mask_iou(seen, truth) > 0.85
    assert mask_iou(proj, seen) > 0.85
    # a straight rope seen 1 cm and 3 cm off: agreement falls, the chamfer grows with the
    # offset (distance to the nearest pixel: offset less half the image width, 2.4 px)
    line = np.stack([np.linspace(-0.2, 0.2, 50), np.full(50, 0.07), np.full(50, RADIUS)], 1)
    here, _ = project_rope(view, line, RADIUS)
    px_per_m = view.K[0, 0] / (0.5 - RADIUS)
    for off in (0.01, 0.03):
        there, _ = project_rope(view, line + np.array([0.0, off, 0.0]), RADIUS)
        assert mask_iou(here, there) < 0.3
        want = off * px_per_m - RADIUS * px_per_m
        assert chamfer_px(here, there) == pytest.approx(want, abs=1.0)


def test_gripper_hides_the_rope_it_is_in_front_of():
    view = _look_down()
    rope = _arc()
    free, _ = project_rope(view, rope, RADIUS)
    # a closed gripper pointing down just above the top of the arc
    pose = np.array([[0.0, 0.15, 0.03, 1.0, 0.0, 0.0, 0.0], [0.6, 0.0, 0.5, 1, 0, 0, 0]])
    opn = np.array([0.1, 1.0])
    hidden, grip = project_rope(view, rope, RADIUS, pose, opn, gripper_mask=True)
    assert hidden.sum() < free.sum() and grip.any()
    assert not (hidden & grip).any()
    _, truth = _render(view, rope, (pose, opn))
    assert mask_iou(hidden, truth) > 0.85
    # behind the camera: nothing is drawn, nothing fails
    behind, _ = project_rope(view, rope + np.array([0.0, 0.0, 1.0]), RADIUS)
    assert not behind.any()


def test_iou_and_chamfer_edge_cases():
    a = np.zeros((20, 20), bool)
    a[5:10, 5:10] = True
    assert mask_iou(a, a) == 1.0 and chamfer_px(a, a) == 0.0
    b = np.roll(a, 3, axis=1)
    assert mask_iou(a, b) == pytest.approx(10 / 40)
    assert chamfer_px(a, b) == pytest.approx(1.2, abs=0.05)  # columns 3, 2, 1, 0, 0 px away
    empty = np.zeros_like(a)
    assert mask_iou(empty, empty) is None and chamfer_px(a, empty) is None
    assert mask_iou(a, empty) == 0.0
