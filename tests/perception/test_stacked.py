"""Strands stacked along a stretch (a tight knot's shallow crossing): thinning makes one edge
between two Ys; it must become one crossing, pairing each strand's own arms, with the strand
whose arms start higher on top."""

from __future__ import annotations

import numpy as np
from perception_helpers import draw_polyline

W = 7


def _shallow_crossing(angle_deg: float = 12.0):
    """Two straight strands crossing at a shallow angle through (100, 100), and their points."""
    t = np.linspace(-90, 90, 181)[:, None]
    a = np.deg2rad(angle_deg / 2)
    s1 = np.hstack([100 + t * np.cos(a), 100 + t * np.sin(a)])
    s2 = np.hstack([100 + t * np.cos(a), 100 - t * np.sin(a)])
    mask = (draw_polyline((200, 200), s1, W) > 0) | (draw_polyline((200, 200), s2, W) > 0)
    return mask, s1, s2


def _near(pts: np.ndarray, strand: np.ndarray, d: float) -> np.ndarray:
    return np.min(np.linalg.norm(pts[:, None] - strand[None], axis=2), axis=1) < d


def _junctions(upper_is_s1: bool):
    from core.perception.centerline import clean_mask, mask_graph
    from core.perception.crossings import find_junctions

    mask, s1, s2 = _shallow_crossing()
    clean, width = clean_mask(mask)
    g = mask_graph(clean, width)

    def cover(pts: np.ndarray) -> float:  # stacked where both strands' footprints overlap
        return float((_near(pts, s1, width / 2) & _near(pts, s2, width / 2)).mean())

    top, other = (s1, s2) if upper_is_s1 else (s2, s1)

    def arm_value(pts: np.ndarray) -> float:  # the upper strand climbs: its arms start higher
        seg = pts[1 : int(1.2 * width) + 1]
        d_top = np.min(np.linalg.norm(seg[:, None] - top[None], axis=2), axis=1)
        d_other = np.min(np.linalg.norm(seg[:, None] - other[None], axis=2), axis=1)
        return 2.0 if float(np.mean(d_top < d_other)) > 0.5 else 1.0

    j = find_junctions(g, width, expected_ends=4, stacked_cover=cover, arm_value=arm_value)
    return g, j, s1, s2, width


def test_a_stacked_stretch_thins_into_two_ys_without_the_layers():
    from core.perception.centerline import clean_mask, mask_graph

    mask, _, _ = _shallow_crossing()
    clean, width = clean_mask(mask)
    g = mask_graph(clean, width)
    deg = g.degree()
    ys = [n for n, d in deg.items() if d == 3]
    assert len(ys) == 2, f"expected the shallow crossing to thin into two Ys, got {deg}"
    stem = [e for e in g.edges.values() if {e.a, e.b} == set(ys)]
    assert stem and stem[0].length > 1.5 * width


def test_stacked_stretch_becomes_one_crossing_with_each_strand_kept_whole():
    for upper_is_s1 in (True, False):
        g, junctions, s1, s2, width = _junctions(upper_is_s1)
        cross = [j for j in junctions.values() if j.kind == "crossing"]
        assert len(cross) == 1 and cross[0].upper is not None
        j = cross[0]
        for k, (a, b) in enumerate(j.pairs):
            ends = [g.branch_points(*j.branches[i])[-1] for i in (a, b)]
            on1 = [bool(_near(e[None], s1, 2.0)[0]) for e in ends]
            on2 = [bool(_near(e[None], s2, 2.0)[0]) for e in ends]
            assert all(on1) != all(on2), "a pair joins the arms of two different strands"
            if k == j.upper:
                assert all(on1) == upper_is_s1, "the strand with the higher arms is not on top"
        assert j.upper_margin > 0


def test_stacked_arms_run_through_the_stretch_and_cross_there():
    g, junctions, s1, s2, width = _junctions(True)
    j = next(j for j in junctions.values() if j.kind == "crossing")
    for a, b in j.pairs:
        pa = g.branch_points(*j.branches[a])
        pb = g.branch_points(*j.branches[b])
        strand = np.concatenate([pa[::-1], pb[1:]])
        # the stretch is kept (no chord jump) and the strand stays near one true line
        assert np.max(np.linalg.norm(np.diff(strand, axis=0), axis=1)) < 2.5
        d1 = np.min(np.linalg.norm(strand[:, None] - s1[None], axis=2), axis=1)
        d2 = np.min(np.linalg.norm(strand[:, None] - s2[None], axis=2), axis=1)
        assert min(d1.max(), d2.max()) < 0.5 * width + 2


def test_lift_puts_a_resting_lower_strand_on_the_table():
    from core.perception.centerline import PlaneFrame, Raster
    from core.perception.lift import lift_path

    # a strand passes under another lying along it: the top seen there is the upper strand's
    # (2 diameters), and on both sides it climbs onto the next crossing (also high)
    occ = np.ones((20, 60), bool)
    raster = Raster(occupancy=occ, height=np.full((20, 60), 0.02), u0=0.0, v0=0.0, cell=0.001)
    frame = PlaneFrame.from_plane(np.array([0.0, 0.0, 1.0]), 0.0)
    xy = np.column_stack([np.arange(5, 55, dtype=float), np.full(50, 10.0)])
    hidden = np.zeros(50, bool)
    hidden[15:35] = True
    _, z_interp = lift_path(raster, frame, xy, hidden, 0.005)
    _, z_rest = lift_path(raster, frame, xy, hidden, 0.005, resting=hidden)
    assert z_interp[25] > 0.012  # interpolated from high neighbours: wrongly lifted
    assert abs(z_rest[25] - 0.005) < 1e-3  # known to rest on the table: one radius
