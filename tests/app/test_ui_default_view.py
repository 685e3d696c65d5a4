"""The default view's drawing rules (issue 14 item 5): labels that do not overlap, a faint
cloud, legend swatches that show their colours, an L1 axis with round numbers."""

from __future__ import annotations

import re

import numpy as np

from app.ui import geometry, style
from app.ui.panels.compare import nice_ceiling


def test_labels_of_nearby_crossings_do_not_overlap() -> None:
    width, height = 0.11, 0.022
    anchors = np.array([[0.0, 0.0, 0.02], [0.03, 0.005, 0.02], [0.05, -0.004, 0.02], [0.5, 0, 0]])
    at = geometry.label_positions(anchors, width, height)
    assert at.shape == anchors.shape
    for i in range(len(at)):
        for j in range(i):
            dx, dy = abs(at[i, 0] - at[j, 0]), abs(at[i, 1] - at[j, 1])
            assert dx >= width or dy >= height, (i, j, at)
    np.testing.assert_allclose(at[0], anchors[0] + [0, 0, 0.01])  # the first stays put
    np.testing.assert_allclose(at[3], anchors[3] + [0, 0, 0.01])  # so does a far one
    np.testing.assert_allclose(at[:, 0], anchors[:, 0])  # moved only in +y


def test_the_cloud_is_faint_and_never_the_ropes_colour() -> None:
    rope = np.array([[217, 51, 38]], np.uint8)
    faint = style.faint_cloud(rope)[0].astype(int)
    assert faint.min() > 150  # pale
    assert (faint.max() - faint.min()) < 0.4 * (217 - 38)  # mostly grey
    grey = style.faint_cloud(np.array([[235, 235, 235]], np.uint8))
    np.testing.assert_array_equal(grey, [[235, 235, 235]])


def test_legend_swatches_are_filled_outlined_boxes_of_their_colours() -> None:
    legend = style.legend_markdown((217, 51, 38), 20)
    fills = re.findall(r"background-color:(#[0-9a-f]{6})", legend)
    start, end = style.skeleton_ends()
    for rgb in (start, end, style.CROSSING_OVER, style.CROSSING_UNDER, style.PARTICLES):
        assert style.hex_colour(rgb) in fills
    assert start != end and start[2] > start[1]  # viridis: purple at the start
    # every swatch has an outline (a white one shows on the white panel)
    assert legend.count("legend-swatch") == len(fills) == legend.count("border:1px solid")
    assert "&#9632;" not in legend  # no bare glyphs in the text colour


def test_l1_axis_tops_are_round() -> None:
    assert nice_ceiling(0.0) == 1.0  # nothing to show: a plain 0-1 axis
    assert nice_ceiling(float("nan")) == 1.0
    assert nice_ceiling(0.0011) == 0.002
    assert nice_ceiling(3.2) == 5.0
    assert nice_ceiling(5.0) == 5.0
    assert nice_ceiling(7.1) == 10.0
    assert nice_ceiling(120.0) == 200.0
