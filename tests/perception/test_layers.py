"""Joint re-pairing of crossing junctions (core.perception.layers) on a figure-eight diagram."""

from __future__ import annotations

import numpy as np
from perception_helpers import draw_polyline


def _figure_eight_mask():
    from core.synth.knots import _base_curve

    xy, _ = _base_curve("figure_eight", np.random.default_rng(0))
    xy = xy - xy.mean(0)
    xy = 70.0 * xy / np.abs(xy).max() + 100.0
    return draw_polyline((200, 200), xy, 7) > 0, xy


def _fractions(path: np.ndarray, truth: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(path[:, None, :] - truth[None, :, :], axis=2)
    return np.argmin(d, axis=1) / (len(truth) - 1)


def _in_order(pts: np.ndarray, truth: np.ndarray, cross, width: float) -> bool:
    """The path follows the true curve monotonically (away from crossings), end to end."""
    s = _fractions(pts, truth)
    far = np.min([np.linalg.norm(pts - j.pos, axis=1) for j in cross], axis=0) > 2 * width
    d = np.diff(s[far])
    return bool((np.all(d > -0.02) or np.all(d < 0.02)) and abs(s[0] - s[-1]) > 0.9)


def test_pair_by_bending_recovers_the_figure_eight_from_wrong_pairings():
    from core.perception.centerline import clean_mask, mask_graph
    from core.perception.crossings import find_junctions, matchings
    from core.perception.layers import UpperBlob, pair_by_bending
    from core.perception.ordering import order_paths

    mask, truth = _figure_eight_mask()
    clean, width = clean_mask(mask)
    g = mask_graph(clean, width)
    junctions = find_junctions(g, width, expected_ends=2)
    cross = [j for j in junctions.values() if j.kind == "crossing" and len(j.branches) == 4]
    assert len(cross) == 4, "the figure-eight diagram should thin into 4 crossing junctions"
    # strands pressed together: make every crossing pair its branches wrongly (the pairing
    # with the most bending), as straightest continuation does in a settled tight knot
    for j in cross:
        j.pairs = max(
            matchings(list(range(4))),
            key=lambda m: sum(float(j.directions[a] @ j.directions[b]) for a, b in m),
        )
    bad = order_paths(g, junctions, width)
    assert not (len(bad) == 1 and not bad[0].closed and _in_order(bad[0].pts, truth, cross, width))
    blobs = [UpperBlob(centre=j.pos.copy(), axis=np.array([1.0, 0.0]), area=50) for j in cross]
    paths = pair_by_bending(g, junctions, blobs, width)
    assert paths is not None and len(paths) == 1 and not paths[0].closed
    assert _in_order(paths[0].pts, truth, cross, width), "the path does not follow the rope"


def test_pair_by_bending_leaves_junctions_off_blobs_alone():
    from core.perception.centerline import clean_mask, mask_graph
    from core.perception.crossings import find_junctions
    from core.perception.layers import UpperBlob, pair_by_bending

    mask, _ = _figure_eight_mask()
    clean, width = clean_mask(mask)
    g = mask_graph(clean, width)
    junctions = find_junctions(g, width, expected_ends=2)
    before = {n: list(j.pairs) for n, j in junctions.items()}
    far = [UpperBlob(centre=np.array([-500.0, -500.0]), axis=np.array([1.0, 0.0]), area=50)]
    assert pair_by_bending(g, junctions, far, width) is None
    assert {n: list(j.pairs) for n, j in junctions.items()} == before
