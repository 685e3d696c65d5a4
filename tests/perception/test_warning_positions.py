"""Perception's warnings name crossings where the labels put them (issue 14 item 4): the rope's
canonical direction is fixed before the warnings are written."""

from __future__ import annotations

import re

import numpy as np

from core.perception.overunder import OverUnder
from core.perception.pipeline import crossings_in_direction


def _rope(reverse: bool) -> np.ndarray:
    """A straight 1 m rope along x; `reverse` makes it start at the larger x (it gets flipped)."""
    nodes = np.c_[np.linspace(0.0, 1.0, 101), np.zeros(101), np.zeros(101)]
    return nodes[::-1].copy() if reverse else nodes


def _numbers(warning: str) -> tuple[int, float, float]:
    m = re.search(r"at C(\d+) \(s = ([\d.]+) over / ([\d.]+) under\)", warning)
    assert m, warning
    return int(m[1]), float(m[2]), float(m[3])


def test_warnings_agree_with_the_crossings_after_a_flip() -> None:
    # Points 42 (over) and 23 (under) as found; the rope starts at the larger x, so it is
    # flipped and the crossing is labelled over@0.58 under@0.77.
    doubtful = OverUnder(True, 0.2, 0.004, 0.0041)
    sure = OverUnder(True, 0.9, 0.008, 0.002)
    decisions = [(0, 42, 23, doubtful), (1, 90, 70, sure)]
    nodes, crossings, warnings, flipped = crossings_in_direction(
        _rope(True), decisions, [False, True]
    )
    assert flipped
    assert nodes[0][0] < nodes[-1][0]
    assert len(warnings) == 1
    i, s_over, s_under = _numbers(warnings[0])
    c = crossings[i]
    assert (s_over, s_under) == (round(c.s_over, 2), round(c.s_under, 2)) == (0.58, 0.77)
    assert c.confidence == doubtful.confidence
    assert "heights 4.0 vs 4.1 mm" in warnings[0]


def test_warnings_unchanged_without_a_flip_and_stacked_wording() -> None:
    decisions = [(0, 60, 10, OverUnder(False, 0.1, float("nan"), float("nan")))]
    nodes, crossings, warnings, flipped = crossings_in_direction(
        _rope(False), decisions, [True], shift=2
    )
    assert not flipped
    i, s_over, s_under = _numbers(warnings[0])
    assert i == 0 and (s_over, s_under) == (0.62, 0.12)
    assert (round(crossings[0].s_over, 2), round(crossings[0].s_under, 2)) == (0.62, 0.12)
    assert "strands lie on each other" in warnings[0]
    np.testing.assert_allclose(crossings[0].position, [0.37, 0.0, 0.0])
