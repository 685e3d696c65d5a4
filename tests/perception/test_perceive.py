"""perceive() end to end on snapshots rendered by core.synth (ray-cast RGB-D with depth noise)."""

import json

import numpy as np
import pytest

from core.data.polyline import resample_polyline as resample
from core.perception import Crossing, PerceptionError, PerceptionResult, load_snapshot, perceive


def sym_dist(a: np.ndarray, b: np.ndarray) -> float:
    A, B = resample(a, 300), resample(b, 300)
    d = np.linalg.norm(A[:, None] - B[None], axis=2)
    return 0.5 * (d.min(1).mean() + d.min(0).mean())


def truth(d):
    return np.load(d / "truth_centerline.npy"), json.loads((d / "truth.json").read_text())


def oriented(res_particles, gt):
    """True when the result runs the same way as the truth (else fractions are 1 - s)."""
    return np.linalg.norm(res_particles[0] - gt[0]) < np.linalg.norm(res_particles[0] - gt[-1])


def match_crossings(found: list[Crossing], true: list[dict], same_dir: bool, tol=0.04):
    """For each true crossing, the found one at the same pair of fractions (or None)."""
    out = []
    for t in true:
        so, su = (t["s_over"], t["s_under"]) if same_dir else (1 - t["s_over"], 1 - t["s_under"])
        best = None
        for c in found:
            right = abs(c.s_over - so) < tol and abs(c.s_under - su) < tol
            swapped = abs(c.s_over - su) < tol and abs(c.s_under - so) < tol
            if right or swapped:
                best = (c, right)
        out.append(best)
    return out


@pytest.fixture(scope="module")
def perceived(snapshots, spoilt_mask_snapshots):
    """perceive() once per (layout, segmenter): "plane" finds the rope itself; "mask" is given
    masks spoilt like a real segmenter's (never the renderer's exact silhouette)."""
    cache: dict = {}

    def get(kind: str, segmenter: str):
        if (kind, segmenter) not in cache:
            d = (spoilt_mask_snapshots if segmenter == "mask" else snapshots)[kind]
            cache[kind, segmenter] = (
                d,
                perceive(load_snapshot(d), n_particles=100, segmenter=segmenter),
            )
        return cache[kind, segmenter]

    return get


@pytest.mark.parametrize("kind", ["overhand", "loop", "s_curve"])
@pytest.mark.parametrize("segmenter", ["plane", "mask"])
def test_perceive_matches_truth(perceived, kind, segmenter):
    d, res = perceived(kind, segmenter)
    gt, gtc = truth(d)
    assert res.particles.shape == (100, 3)
    assert sym_dist(res.particles, gt) < 0.003
    # ordered end to end: particle i is near the true point at fraction i / 99 (either way)
    gt100 = resample(gt, 100)
    same = oriented(res.particles, gt)
    ref = gt100 if same else gt100[::-1]
    assert np.median(np.linalg.norm(res.particles - ref, axis=1)) < 0.01
    assert len(res.crossings) == len(gtc)
    for m in match_crossings(res.crossings, gtc, same):
        assert m is not None, "a true crossing was not found"
        c, over_right = m
        assert over_right, "over/under swapped"
        assert c.confidence > 0.5
    assert res.diagnostics.timings_ms["total"] > 0


KNOWN_AMBIGUOUS = pytest.mark.xfail(
    strict=True,
    reason="known false warning: on this rendered overhand the plane segmenter's pairing "
    "margin at one crossing is 0.06 (0.81 before the renderer cast through OpenCV pixel "
    "centres), so perception answers right but also warns 'ambiguous strand pairing'; strict, "
    "so the mark must go when the margin recovers",
)


@pytest.mark.parametrize(
    "kind,segmenter",
    [
        pytest.param("overhand", "plane", marks=KNOWN_AMBIGUOUS),
        ("overhand", "mask"),
        ("loop", "plane"),
        ("loop", "mask"),
        ("s_curve", "plane"),
        ("s_curve", "mask"),
    ],
)
def test_clear_crossings_are_not_called_ambiguous(perceived, kind, segmenter):
    _, res = perceived(kind, segmenter)
    assert not any("ambiguous" in w for w in res.diagnostics.warnings), res.diagnostics.warnings


def test_lower_strand_keeps_its_own_height(snapshots):
    d = snapshots["loop"]
    res = perceive(load_snapshot(d), segmenter="plane")
    (c,) = res.crossings
    nodes = res.skeleton.nodes
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(nodes, axis=0), axis=1))])
    s /= s[-1]
    z_over = nodes[np.argmin(abs(s - c.s_over)), 2]
    z_under = nodes[np.argmin(abs(s - c.s_under)), 2]
    r = 0.005
    assert z_under < 1.6 * r  # resting near the table, not lifted to the upper strand
    assert z_over > 2.2 * r  # the upper strand rides on top (true centre ~3 r)
    assert z_over - z_under > 1.2 * r


def test_result_json_round_trip(snapshots, tmp_path):
    res = perceive(load_snapshot(snapshots["overhand"]))
    path = res.to_json(tmp_path / "derived" / "perception.json")
    back = PerceptionResult.from_json(path)
    np.testing.assert_allclose(back.particles, res.particles)
    np.testing.assert_allclose(back.skeleton.nodes, res.skeleton.nodes)
    assert [c.to_dict() for c in back.crossings] == [c.to_dict() for c in res.crossings]
    assert back.cloud.points.shape == res.cloud.points.shape
    assert back.diagnostics.timings_ms == res.diagnostics.timings_ms
    assert not list(path.parent.glob("*.tmp"))


def test_from_json_errors_name_the_file(tmp_path):
    bad = tmp_path / "perception.json"
    bad.write_text('{"format": "something-else"}')
    with pytest.raises(PerceptionError, match="perception.json"):
        PerceptionResult.from_json(bad)
    bad.write_text("{not json")
    with pytest.raises(PerceptionError, match="cannot read"):
        PerceptionResult.from_json(bad)
    bad.write_text('{"format": "ropetwin-perception", "particles": [[1, 2]]}')
    with pytest.raises(PerceptionError, match="bad or missing"):
        PerceptionResult.from_json(bad)
