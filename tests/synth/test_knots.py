"""Knot diagrams: intended crossing counts, over/under structure, crossing recovery."""

from __future__ import annotations

import numpy as np
import pytest

from core.data.polyline import cumulative_arc_length as arc_length
from core.synth.knots import (
    KNOT_CROSSINGS,
    KNOT_TYPES,
    TrueCrossing,
    find_crossings,
    gauss_code,
    is_alternating,
    make_layout,
    same_topology,
)


@pytest.mark.parametrize("kind", KNOT_TYPES)
def test_layouts_have_intended_crossings(kind):
    rng = np.random.default_rng(11)
    r = 0.005
    for _ in range(3):
        lay = make_layout(kind, 0.8, r, rng, n_points=300)
        assert lay.centerline.shape == (300, 3)
        assert len(lay.crossings) == KNOT_CROSSINGS[kind]
        assert lay.length == pytest.approx(0.8, rel=0.03)
        # rope rests on the table (lowest centre at one radius) and lies in the workspace
        assert lay.centerline[:, 2].min() == pytest.approx(r, abs=1e-6)
        assert np.abs(lay.centerline[:, :2]).max() < 0.5
        for c in lay.crossings:
            assert 0.0 <= c.s_over <= 1.0 and 0.0 <= c.s_under <= 1.0
            assert abs(c.s_over - c.s_under) > 0.05
            assert c.gap >= 1.5 * r  # upper strand really lies above the lower one
            # the over strand at s_over is the higher one at the crossing point
            s = arc_length(lay.centerline) / lay.length
            z_over = np.interp(c.s_over, s, lay.centerline[:, 2])
            z_under = np.interp(c.s_under, s, lay.centerline[:, 2])
            assert z_over > z_under + r
            p_over = np.array([np.interp(c.s_over, s, lay.centerline[:, k]) for k in (0, 1)])
            p_under = np.array([np.interp(c.s_under, s, lay.centerline[:, k]) for k in (0, 1)])
            np.testing.assert_allclose(p_over, c.position[:2], atol=0.004)
            np.testing.assert_allclose(p_under, c.position[:2], atol=0.004)
        if kind in ("overhand", "figure_eight"):
            assert is_alternating(lay.crossings)  # a real knot, not an unknot diagram


def test_layouts_vary_with_the_seed():
    a = make_layout("overhand", 0.8, 0.005, np.random.default_rng(1))
    b = make_layout("overhand", 0.8, 0.005, np.random.default_rng(2))
    a2 = make_layout("overhand", 0.8, 0.005, np.random.default_rng(1))
    assert np.abs(a.centerline - b.centerline).max() > 0.01
    np.testing.assert_array_equal(a.centerline, a2.centerline)


def test_find_crossings_on_a_hand_made_crossing():
    # strand 1 along x at z = 0.015 (over), strand 2 comes back along y at z = 0.005 (under)
    a = np.stack([np.linspace(-0.1, 0.1, 21), np.zeros(21), np.full(21, 0.015)], 1)
    turn = np.array([[0.1, 0.05, 0.005], [0.0, 0.1, 0.005]])
    b = np.stack([np.zeros(21), np.linspace(0.1, -0.1, 21), np.full(21, 0.005)], 1)
    line = np.vstack([a, turn, b[1:]])
    cr = find_crossings(line)
    assert len(cr) == 1
    s = arc_length(line) / arc_length(line)[-1]
    assert cr[0].s_over == pytest.approx(s[10], abs=1e-6)
    assert cr[0].s_under == pytest.approx(s[len(a) + 2 + 9], abs=1e-6)
    np.testing.assert_allclose(cr[0].position, [0, 0, 0.01], atol=1e-9)
    assert cr[0].gap == pytest.approx(0.01)
    # flipping heights swaps over and under
    flipped = line.copy()
    flipped[:, 2] = 0.02 - flipped[:, 2]
    cf = find_crossings(flipped)
    assert cf[0].s_over == pytest.approx(cr[0].s_under) and cf[0].s_under == pytest.approx(
        cr[0].s_over
    )


def test_topology_comparison():
    lay = make_layout("figure_eight", 0.9, 0.006, np.random.default_rng(5))
    code = gauss_code(lay.crossings)
    assert len(code) == 8 and sorted(k for k, _ in code) == [0, 0, 1, 1, 2, 2, 3, 3]
    assert same_topology(lay.crossings, lay.crossings)
    # swapping over/under of one crossing changes the knot
    c0 = lay.crossings[0]
    changed = [TrueCrossing(c0.s_under, c0.s_over, c0.position), *lay.crossings[1:]]
    assert not same_topology(lay.crossings, changed)
    assert not same_topology(lay.crossings, lay.crossings[:-1])
    d = TrueCrossing.from_dict(c0.to_dict())
    assert d == c0


def test_bad_kind_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown knot kind"):
        make_layout("bowline", 0.8, 0.005, np.random.default_rng(0))
