"""trace_mask on the hard case classes, with ground truth (core.synth.trace_cases fixtures).

Fixtures (672 x 896 masks + truth) were written by
`python -m core.synth.trace_cases tests/perception/data/trace_cases` (seed 0): crossings at 10,
15, 20 and 90 degrees, loops closing at 10-30 degree crossings, strands in contact (two ropes,
and one rope folded back on itself), 3 and 4 ropes in one mask; widths 8-40 px.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from core.perception.trace import trace_mask_detailed
from core.synth.trace_cases import crossings_of, load_case

DATA = Path(__file__).parent / "data" / "trace_cases"


def _case(name: str):
    return load_case(DATA / f"{name}.png")


def _dense(p: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(0.0, s[-1], 1.0)
    return np.column_stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])])


def _follows(path: np.ndarray, rope: np.ndarray, w: float) -> bool:
    """The path runs along the whole rope and nowhere else (mean < w/4, farthest < w)."""
    r, p = _dense(rope[:, :2]), _dense(path)
    d_rp, _ = cKDTree(p).query(r)
    d_pr, _ = cKDTree(r).query(p)
    return 0.5 * (d_rp.mean() + d_pr.mean()) < 0.25 * w and max(d_rp.max(), d_pr.max()) < w


def _assert_one_path_per_rope(case, paths) -> None:
    assert len(paths) == len(case.ropes), f"{case.name}: {len(paths)} paths"
    left = list(range(len(paths)))
    for k, rope in enumerate(case.ropes):
        hit = [i for i in left if _follows(paths[i].pts, rope, case.width)]
        assert hit, f"{case.name}: rope {k} is not followed end to end by one path"
        left.remove(hit[0])


@pytest.mark.parametrize(
    "name", ["crossing_10deg_w16", "crossing_15deg_w40", "crossing_20deg_w8", "crossing_90deg_w24"]
)
def test_two_ropes_crossing_at_any_angle(name):
    """Shallow crossings merge into one long blob: the strands are still paired through it,
    each rope comes out as one path, and the blob is one crossing (no spurious path)."""
    case, mask = _case(name)
    paths, info = trace_mask_detailed(mask)
    _assert_one_path_per_rope(case, paths)
    kinds = [j.kind for j in info["junctions"].values()]
    assert kinds.count("crossing") == 1 and "touch" not in kinds
    (j,) = [j for j in info["junctions"].values() if j.kind == "crossing"]
    assert np.linalg.norm(j.pos - crossings_of(case.ropes)[0]["xy"]) < 1.5 * case.width
    for p in paths:
        assert len([q for q in p.passes if q.junction == j.node]) == 1


@pytest.mark.parametrize("name", ["loop_10deg_w24", "loop_15deg_w8", "loop_30deg_w40"])
def test_loop_closing_at_a_shallow_crossing_is_one_open_path(name):
    """A loop whose passes cross at 10-30 degrees: one open path (not a ring plus two pieces)
    that passes its crossing twice."""
    case, mask = _case(name)
    paths, info = trace_mask_detailed(mask)
    _assert_one_path_per_rope(case, paths)
    (p,) = paths
    assert not p.closed
    (j,) = [j for j in info["junctions"].values() if j.kind == "crossing"]
    assert len([q for q in p.passes if q.junction == j.node]) == 2


@pytest.mark.parametrize(
    "name", ["contact_pair_w16_0", "contact_pair_w40_1", "contact_racket_w24_0"]
)
def test_strands_in_contact_along_a_stretch(name):
    """Strands lying side by side (touching or pressed) along a stretch keep their sides: no
    crossing is made up there and every rope is one path (the folded rope included)."""
    case, mask = _case(name)
    assert not crossings_of(case.ropes)
    paths, info = trace_mask_detailed(mask)
    _assert_one_path_per_rope(case, paths)
    kinds = [j.kind for j in info["junctions"].values()]
    assert "crossing" not in kinds and "touch" not in kinds
    assert kinds.count("contact") == 1


@pytest.mark.parametrize("name", ["multi_3ropes_w16", "multi_4ropes_w24"])
def test_several_ropes_in_one_mask(name):
    case, mask = _case(name)
    paths, info = trace_mask_detailed(mask)
    _assert_one_path_per_rope(case, paths)
    kinds = [j.kind for j in info["junctions"].values()]
    assert kinds.count("crossing") == len(crossings_of(case.ropes))


def test_stage_times_are_reported():
    case, mask = _case("crossing_90deg_w24")
    _, info = trace_mask_detailed(mask)
    assert set(info["timings_ms"]) == {"clean", "skeleton", "crossings", "ordering"}
    assert info["scale"] == 2  # a 24 px rope is thinned on a 2x coarser grid


def test_shallow_loop_snapshot_through_perceive(tmp_path):
    """RGB-D: a rope whose loop closes at a 15 degree crossing, rendered in 4 views, comes out
    of perceive as one rope with that one crossing and the right strand on top."""
    from core.perception import perceive
    from core.synth.knots import find_crossings
    from core.synth.render import default_wrist_cameras, render_snapshot

    case, _ = _case("loop_15deg_w8")
    c = case.ropes[0] * (0.010 / case.width)  # the rope is 10 mm wide
    c[:, :2] -= c[:, :2].mean(0)
    truth = find_crossings(c, min_separation=0.01)
    assert len(truth) == 1
    rng = np.random.default_rng(0)
    cams = default_wrist_cameras(4, 640, 480, rng=rng, jitter=0.01)
    d = render_snapshot(tmp_path / "snap", c, 0.005, (0.8, 0.3, 0.2), cams, rng=rng)
    res = perceive(d, segmenter="plane")
    assert len(res.crossings) == 1
    got, t = res.crossings[0], truth[0]
    flip = np.linalg.norm(res.particles[0] - c[0]) > np.linalg.norm(res.particles[0] - c[-1])
    so, su = (1 - t.s_over, 1 - t.s_under) if flip else (t.s_over, t.s_under)
    assert abs(got.s_over - so) < 0.05 and abs(got.s_under - su) < 0.05
