"""Correct a demo without the app: flip a crossing of its skeleton and apply it as a revision.

A demo is made from a synthetic loop layout (one crossing) whose skeleton is written as the
demo's perception result; `core.annotate` flips the crossing, lifts the new over strand and
resamples the rope to particles, and the demo's revision store keeps the correction.

.venv/bin/python examples/annotate_apply_correction.py [--out /tmp/ropetwin_annotate] [--playback]
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np

from core.annotate.apply import apply_edits, current_skeleton
from core.data.polyline import cumulative_arc_length, resample_polyline
from core.data.rope_params import ROPE_PRESETS
from core.data.store import Dataset
from core.perception.derived import initial_particles, write_perception
from core.perception.result import Diagnostics, PerceptionResult, PointCloud
from core.perception.skeleton import Crossing, Skeleton
from core.synth.knots import make_layout


def height_at(nodes: np.ndarray, s: float) -> float:
    """z of the polyline at arc-length fraction s."""
    cum = cumulative_arc_length(nodes)
    return float(np.interp(s * cum[-1], cum, nodes[:, 2]))


def make_demo(out: Path):
    """A one-demo dataset whose perception result is a loop layout with one crossing."""
    params = ROPE_PRESETS["rope_a"]
    ds = Dataset.create(out, "annotate-demo", {"rope_a": params})
    poses = np.zeros((10, 16))
    poses[:, [3, 11]] = 1.0  # top-down grippers (xyzw), parked open
    poses[:, [7, 15]] = 1.0
    poses[:, [0, 8]] = -0.3, 0.3
    poses[:, [2, 10]] = 0.3
    demo = ds.add_demo("demo_000", "rope_a", "train", "synthetic", poses)
    layout = make_layout("loop", params.length, params.radius, np.random.default_rng(0))
    nodes = resample_polyline(layout.centerline, 60)
    crossings = [
        Crossing(c.s_over, c.s_under, np.asarray(c.position), 0.4) for c in layout.crossings
    ]
    particles = resample_polyline(nodes, params.n_particles)
    write_perception(
        demo,
        PerceptionResult(
            particles=particles,
            crossings=crossings,
            skeleton=Skeleton(nodes, crossings),
            cloud=PointCloud(np.zeros((0, 3)), np.zeros((0, 3))),
            diagnostics=Diagnostics(warnings=["ambiguous over/under (example)"]),
        ),
    )
    return demo


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("/tmp/ropetwin_annotate"), help="dataset")
    ap.add_argument(
        "--playback", action="store_true", help="also replay the teleop from the corrected rope"
    )
    args = ap.parse_args()
    shutil.rmtree(args.out, ignore_errors=True)
    demo = make_demo(args.out)

    skel = current_skeleton(demo)  # no revision yet: the perception's skeleton
    (c,) = skel.to_arclength()
    print(f"perception: over strand at s = {c['s_over']:.3f}, under at s = {c['s_under']:.3f}")
    rev = apply_edits(demo, [{"op": "flip", "crossing": 0}], author="example", base=None)
    (c,) = rev.crossings
    print(f"saved revision {rev.number}: over strand now at s = {c['s_over']:.3f}")
    p0 = initial_particles(demo)
    z_over, z_under = height_at(p0, c["s_over"]), height_at(p0, c["s_under"])
    print(f"corrected rope: over strand {1000 * z_over:.1f} mm high, under {1000 * z_under:.1f} mm")
    assert z_over > z_under
    if args.playback:
        from core.pipeline import playback_is_current, rebuild_playback

        result = rebuild_playback(demo)  # plays from revision 1's particles, writes derived/
        print(f"playback: {len(result)} frames, current: {playback_is_current(demo)}")


if __name__ == "__main__":
    main()
