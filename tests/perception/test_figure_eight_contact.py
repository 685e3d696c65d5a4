"""perceive() on settled figure-eight knots whose strands lie in contact next to crossings.

The centerlines (data/figure_eight_settled.json) are ground truth of tight figure-eights settled
in the world sim (Newton's VBD cable); here they are rendered again with core.synth.render
(4 hand-held views, depth noise). Seen from above, two strands run side by side into a crossing:
their footprint is one double-width blob that never narrows to one rope, so the footprint alone
reads them as strands in contact; the height (one strand lies on the other) says they cross.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from perception_helpers import draw_polyline

from core.data.polyline import resample_polyline
from core.perception import load_snapshot, perceive
from core.perception.skeleton import point_fraction
from core.synth.knots import find_crossings

DATA = Path(__file__).parent / "data" / "figure_eight_settled.json"


def _render(tmp: Path, name: str, seed: int) -> tuple[Path, np.ndarray]:
    """One snapshot of a stored settled centerline, cameras jittered as the dataset's are."""
    from core.synth.render import default_wrist_cameras, render_snapshot, table_mesh

    data = json.loads(DATA.read_text())
    c = np.asarray(data["centerlines"][name], dtype=np.float64)
    rng = np.random.default_rng(seed)
    centre = np.r_[c[:, :2].mean(axis=0), 0.0]
    cams = default_wrist_cameras(4, 640, 480, center=centre, rng=rng, jitter=0.01)
    d = tmp / f"{name}_{seed}"
    render_snapshot(d, c, data["radius"], data["colour"], cams, rng=rng, table=table_mesh())
    return d, c


def _fractions(particles: np.ndarray, truth: np.ndarray) -> np.ndarray:
    dense = resample_polyline(truth, 2000)
    return np.array([point_fraction(dense, p) for p in particles])


@pytest.mark.parametrize("name,seed", [("synth_0082", 2), ("synth_0086", 0)])
def test_settled_figure_eight_with_strands_in_contact(tmp_path, name, seed):
    d, truth = _render(tmp_path, name, seed)
    res = perceive(load_snapshot(d), segmenter="plane")
    s = _fractions(res.particles, truth)
    flipped = bool(s[-1] < s[0])
    s = 1.0 - s if flipped else s
    assert np.all(np.diff(s) > -0.005), "the particles do not follow the rope end to end"
    true = find_crossings(truth)
    assert len(true) == 4
    assert len(res.crossings) == 4, f"found {len(res.crossings)} crossings, the knot has 4"
    for t in true:
        so, su = (1 - t.s_over, 1 - t.s_under) if flipped else (t.s_over, t.s_under)
        hit = [c for c in res.crossings if abs(c.s_over - so) < 0.05 and abs(c.s_under - su) < 0.05]
        assert hit, f"crossing at s = {so:.2f} over {su:.2f} not found (or over/under wrong)"


def test_strands_touching_side_by_side_are_a_contact_not_a_crossing():
    """Two parallel strands touching at one spot thin into an H (two Ts and a short bridge);
    merged into one junction, each strand still passes straight through its own T."""
    from core.perception.centerline import clean_mask, distance_px, local_width, mask_graph
    from core.perception.crossings import find_junctions

    t = np.linspace(20, 180, 161)
    a = np.column_stack([np.full_like(t, 100.0), t])
    b = np.column_stack([np.full_like(t, 110.0), t])
    mask = (draw_polyline((200, 220), a, 7) > 0) | (draw_polyline((200, 220), b, 7) > 0)
    mask[97:103, 100:113] = True  # the strands touch here
    clean, width = clean_mask(mask)
    dt = distance_px(clean)
    g = mask_graph(clean, width, dt)
    junctions = find_junctions(g, width, local_width=lambda p: local_width(dt, p))
    (j,) = junctions.values()
    assert len(j.branches) == 4, "the two Ts should merge into one 4-way junction"
    for p, q in j.pairs:  # each pair keeps to one strand: both its far ends at the same x
        ends = [g.branch_points(*j.branches[i])[-1] for i in (p, q)]
        assert abs(ends[0][0] - ends[1][0]) < 2.0, "a pair jumps from one strand to the other"
    assert j.kind == "contact"
