"""trace_mask on constructed masks with known answers."""

import numpy as np
import pytest
from perception_helpers import draw_polyline

from core.perception import PerceptionError, trace_mask
from core.perception.trace import trace_mask_detailed


def _dist_to(path: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance of every point of `pts` to the nearest point of `path`."""
    return np.min(np.linalg.norm(pts[:, None] - path[None], axis=2), axis=1)


def _monotone(path: np.ndarray, curve: np.ndarray, step: int = 5) -> bool:
    """The path follows `curve` in order (either way): its nearest curve index rarely goes back.

    Near a crossing the nearest curve point may sit on the other strand, so a few steps (<3%)
    may go against the main direction.
    """
    idx = np.argmin(np.linalg.norm(path[::step, None] - curve[None], axis=2), axis=1)
    d = np.diff(idx)
    major = np.sign(np.sum(d))
    return bool(np.mean(d * major < 0) < 0.03 and abs(idx[-1] - idx[0]) > 0.8 * len(curve))


def _dense(p0, p1, n=200):
    return np.linspace(p0, p1, n)


def test_straight_rope():
    m = draw_polyline((120, 300), np.array([[20, 60], [280, 60]]), 9)
    paths = trace_mask(m)
    assert len(paths) == 1
    p = paths[0]
    ends = sorted([tuple(p[0]), tuple(p[-1])])
    assert ends[0][0] < 25 and ends[1][0] > 275
    assert np.all(np.abs(p[:, 1] - 60) < 1.5)
    assert np.all(np.diff(p[:, 0]) * np.sign(p[-1, 0] - p[0, 0]) >= 0)  # monotone


def test_two_ropes_crossing_in_one_mask():
    a = np.array([[20, 30], [380, 270]])
    b = np.array([[20, 270], [380, 30]])
    m = np.maximum(draw_polyline((300, 400), a, 9), draw_polyline((300, 400), b, 9))
    paths, info = trace_mask_detailed(m)
    assert len(paths) == 2
    kinds = [j.kind for j in info["junctions"].values()]
    assert kinds.count("crossing") == 1
    for p in (pp.pts for pp in paths):
        near_a = _dist_to(_dense(*a), p).max()
        near_b = _dist_to(_dense(*b), p).max()
        assert min(near_a, near_b) < 4.0  # each path follows one rope straight through


def test_shallow_crossing_two_y_junctions_merged():
    a = np.array([[10, 110], [390, 190]])
    b = np.array([[10, 190], [390, 110]])  # ~24 degrees apart
    m = np.maximum(draw_polyline((300, 400), a, 9), draw_polyline((300, 400), b, 9))
    paths, info = trace_mask_detailed(m)
    assert len(paths) == 2
    assert [j.kind for j in info["junctions"].values()].count("crossing") == 1
    for p in (pp.pts for pp in paths):
        assert min(_dist_to(_dense(*a), p).max(), _dist_to(_dense(*b), p).max()) < 5.0


def test_one_loop_passes_its_crossing_twice():
    t = np.linspace(-2.5, 2.5 + 2 * np.pi, 600)
    pts = np.column_stack([60 + 25 * (t - 2.2 * np.sin(t)), 150 - 60 * np.cos(t)])
    m = draw_polyline((300, 400), pts, 9)
    paths, info = trace_mask_detailed(m)
    assert len(paths) == 1
    p = paths[0]
    crossings = [n for n, j in info["junctions"].items() if j.kind == "crossing"]
    assert len(crossings) == 2  # this trochoid has two loops
    for n in crossings:
        assert sum(1 for q in p.passes if q.junction == n) == 2
    assert _monotone(p.pts, pts)  # the order follows the drawn curve


def test_overhand_knot_mask(layouts):
    lay = layouts["overhand"]
    xy = lay.centerline[:, :2]
    xy = (xy - xy.min(0)) * 2000 + 20  # 0.5 mm pixels: rope 20 px wide
    shape = (int(xy[:, 1].max()) + 20, int(xy[:, 0].max()) + 20)
    m = draw_polyline(shape, xy, 20)
    paths, info = trace_mask_detailed(m)
    assert len(paths) == 1
    p = paths[0]
    assert [j.kind for j in info["junctions"].values()].count("crossing") == 3
    assert len(p.passes) == 6
    assert _dist_to(p.pts, xy).mean() < 3.0
    assert _monotone(p.pts, xy)


def test_closed_ring():
    t = np.linspace(0, 2 * np.pi, 400)
    pts = np.column_stack([150 + 100 * np.cos(t), 150 + 100 * np.sin(t)])
    paths = trace_mask(draw_polyline((300, 300), pts, 9))
    assert len(paths) == 1
    np.testing.assert_allclose(paths[0][0], paths[0][-1])
    r = np.linalg.norm(paths[0] - 150, axis=1)
    assert np.all(np.abs(r - 100) < 2.0)


def test_end_touching_rope_is_not_a_crossing():
    m = np.maximum(
        draw_polyline((300, 300), np.array([[20, 150], [280, 150]]), 11),
        draw_polyline((300, 300), np.array([[150, 20], [150, 150]]), 11),
    )
    paths, info = trace_mask_detailed(m)
    kinds = [j.kind for j in info["junctions"].values()]
    assert "crossing" not in kinds and kinds.count("touch") == 1
    assert len(paths) == 2
    straight = paths[0]  # longest first
    assert np.all(np.abs(straight.pts[:, 1] - 150) < 2.0)
    stub = paths[1]
    assert "touch" in (stub.start_kind, stub.end_kind)


def test_holes_and_ragged_edges():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 300)
    pts = np.column_stack([30 + 340 * t, 150 + 60 * np.sin(2 * np.pi * t)])
    m = draw_polyline((300, 400), pts, 13) > 0
    edge = m ^ np.roll(m, 1, axis=0) | m ^ np.roll(m, 1, axis=1)
    m = m & ~(edge & (rng.random(m.shape) < 0.5))  # ragged boundary
    m = m | (np.roll(edge, 2, axis=0) & (rng.random(m.shape) < 0.3))  # bumps
    holes = rng.random(m.shape) < 0.03  # pinholes inside
    m = m & ~holes
    paths = trace_mask(m.astype(np.uint8))
    assert len(paths) == 1
    assert _dist_to(paths[0], pts).max() < 4.0
    assert _dist_to(pts, paths[0]).max() < 8.0  # covers the rope end to end


def test_end_at_image_border():
    pts = np.array([[0, 50], [150, 60], [299, 200]])
    m = draw_polyline((300, 300), pts, 9)
    paths = trace_mask(m)
    assert len(paths) == 1
    ends = np.array([paths[0][0], paths[0][-1]])
    assert min(ends[:, 0].min(), 300 - ends[:, 0].max(), 300 - ends[:, 1].max()) < 8


def test_ropes_side_by_side_and_several_ropes():
    m = np.zeros((200, 400), np.uint8)
    for y in (60, 72, 140):  # two ropes 3 px apart, a third further away
        m |= draw_polyline((200, 400), np.array([[20, y], [380, y]]), 9)
    paths = trace_mask(m)
    assert len(paths) == 3
    ys = sorted(float(np.median(p[:, 1])) for p in paths)
    np.testing.assert_allclose(ys, [60, 72, 140], atol=1.5)


def test_depth_breaks_pairing_tie():
    """Two ropes meet at right angles at a bend: depth tells which branches belong together."""
    m = np.maximum(
        draw_polyline((300, 300), np.array([[20, 150], [150, 150], [150, 20]]), 9),
        draw_polyline((300, 300), np.array([[280, 150], [150, 150], [150, 280]]), 9),
    )
    depth = np.zeros(m.shape)
    depth[:, :] = 0.6
    depth[150:, 150:] = 0.6
    depth[:150, :150] = 0.6
    depth[151:, :] = 0.5
    depth[:, 151:] = 0.5
    depth[:149, :149] = 0.6
    paths = trace_mask(m, depth)
    assert len(paths) == 2
    for p in paths:
        q = p[len(p) // 4], p[3 * len(p) // 4]
        # each rope stays on its own depth level: both quarter points on the same side
        same = [(x < 150 and y < 151) or (x < 151 and y < 150) for x, y in q]
        assert same[0] == same[1]


def test_empty_and_speck_masks_raise():
    with pytest.raises(PerceptionError, match="empty"):
        trace_mask(np.zeros((50, 50), np.uint8))
    m = np.zeros((50, 50), np.uint8)
    m[10, 10] = 1
    with pytest.raises(PerceptionError):
        trace_mask(m)


def test_single_loop_whose_two_junctions_are_also_joined_by_the_loop():
    """The loop edge runs between the same two Y nodes as the short crossing edge."""
    t = np.linspace(-2.8, 2.8, 400)
    pts = np.column_stack([90 + 30 * (t - 2.2 * np.sin(t)), 75 - 40 * np.cos(t)])
    paths, info = trace_mask_detailed(draw_polyline((140, 200), pts, 11))
    assert len(paths) == 1
    assert [j.kind for j in info["junctions"].values()] == ["crossing"]
    assert len(paths[0].passes) == 2
    assert _monotone(paths[0].pts, pts)


def test_one_rope_prior_repairs_a_split_off_ring():
    """Pairing a junction badly splits a ring off; order_one_rope finds the one-piece pairing."""
    from core.perception.ordering import order_one_rope, order_paths

    t = np.linspace(-2.8, 2.8, 400)
    pts = np.column_stack([90 + 30 * (t - 2.2 * np.sin(t)), 75 - 40 * np.cos(t)])
    _, info = trace_mask_detailed(draw_polyline((140, 200), pts, 11))
    g, junctions, w = info["graph"], info["junctions"], info["width"]
    (j,) = [j for j in junctions.values() if j.kind == "crossing"]
    good = list(j.pairs)
    j.pairs = list(j.options[1][1])  # force the worse pairing: loop closes on itself
    bad = order_paths(g, junctions, w)
    assert any(p.closed for p in bad)
    paths, changed = order_one_rope(g, junctions, w)
    assert changed == 1 and len(paths) == 1 and not paths[0].closed
    assert sorted(j.pairs) == sorted(good) or _monotone(paths[0].pts, pts)


def test_skeleton_of_junction_pixels_only():
    """A skeleton with no two-neighbour pixel at all (a plus sign: one junction cluster) gives
    one node and no edge (a fuzz finding: the vectorised tracer indexed an empty chain list)."""
    from core.perception.graph import _trace_pixels

    sk = np.zeros((5, 5), bool)
    sk[2, 1:4] = True
    sk[1:4, 2] = True
    g = _trace_pixels(sk)
    assert len(g.nodes) == 1 and not g.edges
