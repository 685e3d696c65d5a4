"""Over/under from rendered depth: swap which strand is lifted and the answer must swap too."""

import json

import numpy as np
import pytest
from perception_helpers import render_layout

from core.perception import load_snapshot, perceive
from core.perception.ordering import refine_crossing


def _swap_over_under(layout):
    """The same 2D loop, but with the other strand lifted over the crossing."""
    from core.data.polyline import cumulative_arc_length as arc_length
    from core.synth.knots import KnotLayout, find_crossings

    cl = layout.centerline.copy()
    (c,) = layout.crossings
    s = arc_length(cl)
    s /= s[-1]
    bump = cl[:, 2] - layout.radius
    shift = c.s_under - c.s_over
    cl[:, 2] = layout.radius + np.interp(s - shift, s, bump, left=0.0, right=0.0)
    return KnotLayout(layout.kind, cl, find_crossings(cl), layout.radius)


@pytest.fixture(scope="module")
def swapped_snapshot(tmp_path_factory, layouts):
    lay = _swap_over_under(layouts["loop"])
    assert len(lay.crossings) == 1
    return render_layout(tmp_path_factory.mktemp("swap"), "swapped", lay, seed=5), lay


def test_swapping_the_lifted_strand_swaps_the_answer(snapshots, swapped_snapshot, layouts):
    orig = perceive(load_snapshot(snapshots["loop"]), segmenter="plane")
    d, lay = swapped_snapshot
    swap = perceive(load_snapshot(d), segmenter="plane")
    (a,), (b,) = orig.crossings, swap.crossings
    # same crossing (same pair of fractions), other strand on top
    assert {round(a.s_over, 1), round(a.s_under, 1)} == {round(b.s_over, 1), round(b.s_under, 1)}
    assert abs(a.s_over - b.s_under) < 0.03 and abs(a.s_under - b.s_over) < 0.03
    truth = json.loads((d / "truth.json").read_text())[0]
    gt = np.load(d / "truth_centerline.npy")
    same_dir = np.linalg.norm(swap.particles[0] - gt[0]) < np.linalg.norm(
        swap.particles[0] - gt[-1]
    )
    want_over = truth["s_over"] if same_dir else 1 - truth["s_over"]
    assert abs(b.s_over - want_over) < 0.03
    assert a.confidence > 0.5 and b.confidence > 0.5


def test_refine_crossing_moves_to_the_2d_intersection():
    t = np.linspace(-2.8, 2.8, 561)
    pts = np.column_stack([30 * (t - 2.2 * np.sin(t)), -40 * np.cos(t)])
    # the true self-intersection: x = 0 on both sides of t = 0, at t = +-t*
    i_true = np.argmin(np.abs(pts[: len(t) // 2, 0]))
    j_true = len(t) - 1 - i_true
    i, j = refine_crossing(pts, i_true + 12, j_true - 9, 30)
    assert abs(i - i_true) <= 1 and abs(j - j_true) <= 1
    # no intersection within reach: unchanged
    assert refine_crossing(pts, 100, 400, 5) == (100, 400)
