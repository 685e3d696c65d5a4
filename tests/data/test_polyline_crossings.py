"""core.data.polyline's 2D segment intersection, the one routine behind the sim's topology
check, the knot generator, the rollout crossing count and perception's crossing refinement."""

from __future__ import annotations

import numpy as np
import pytest

from core.data.polyline import segment_pairs, self_intersections
from core.data.teleop import sign_consistent


def test_a_loop_crosses_itself_once_where_expected() -> None:
    # a path that runs right, loops up and back down through itself at (0.5, 0)
    pts = np.array([[0, 0], [1, 0], [1, 1], [0.5, 1], [0.5, -1]], dtype=float)
    i, j, t, u = self_intersections(pts)
    assert (i.tolist(), j.tolist()) == ([0], [3])
    np.testing.assert_allclose(pts[0] + t[0] * (pts[1] - pts[0]), [0.5, 0.0])
    np.testing.assert_allclose(pts[3] + u[0] * (pts[4] - pts[3]), [0.5, 0.0])
    assert len(self_intersections(pts, min_gap=4)[0]) == 0  # segments 0 and 3 are 3 apart


def test_bounds_decide_touching_ends() -> None:
    p = np.array([[0.0, 0.0]])
    r = np.array([[1.0, 0.0]])
    q = np.array([[1.0, -1.0], [0.5, 1.0], [0.0, 1.0]])
    s = np.array([[0.0, 2.0], [0.0, -2.0], [1.0, 0.0]])  # ends on, crosses, parallel to p
    t, u, ok = segment_pairs(p, r, q, s)
    assert ok.tolist() == [[True, True, False]]
    np.testing.assert_allclose(t[0, :2], [1.0, 0.5])
    pts = np.array([[0, 0], [1, 0], [1, 1], [1, -1]], dtype=float)  # touches at the end
    for bounds, n in (("closed", 1), ("half-open", 0), ("open", 0)):
        assert len(self_intersections(pts, bounds=bounds)[0]) == n, bounds
    with pytest.raises(ValueError, match="bounds"):
        self_intersections(pts, bounds="inside")


def test_blocks_do_not_change_the_answer() -> None:
    walk = np.cumsum(np.random.default_rng(3).normal(0, 0.02, (300, 3)), axis=0)
    whole = self_intersections(walk, block=10_000)
    assert len(whole[0]) > 20
    for a, b in zip(whole, self_intersections(walk, block=7), strict=True):
        np.testing.assert_array_equal(a, b)
    assert (np.diff(whole[0]) >= 0).all()  # ordered by i


def test_sign_consistent_matches_the_sequential_rule() -> None:
    q = np.random.default_rng(0).normal(size=(500, 4))
    out = sign_consistent(q)
    ref = q.copy()
    for k in range(1, len(ref)):  # the rule as stated: flip when the dot with the previous < 0
        if ref[k] @ ref[k - 1] < 0:
            ref[k] = -ref[k]
    np.testing.assert_array_equal(out, ref)
    assert (np.einsum("ij,ij->i", out[1:], out[:-1]) >= 0).all()
