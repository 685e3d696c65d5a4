"""core.pipeline on a real (tiny) synthetic demo: perception + playback into derived/."""

from __future__ import annotations

import numpy as np
import pytest

from core.data.store import Dataset
from core.perception.derived import read_perception
from core.pipeline import playback_is_current, process_dataset, process_demo
from core.sim.derived import read_playback


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory) -> Dataset:
    from core.synth.generate import generate_dataset

    out = tmp_path_factory.mktemp("pipe") / "tiny"
    return generate_dataset(
        out,
        preset="sample",
        n_demos=1,
        progress=False,
        snapshot_size=(320, 240),
        wrist_size=(32, 32),
        max_duration=1.0,
        world_particles=80,
        settle_seconds=0.3,
    )


def test_process_writes_perception_and_playback(tiny_dataset: Dataset) -> None:
    outcomes = process_dataset(tiny_dataset, progress=False)
    (outcome,) = outcomes.values()
    assert outcome.ok, outcome.traceback
    demo = tiny_dataset.demo(outcome.demo_id)
    perception = read_perception(demo)
    playback = read_playback(demo)
    assert perception is not None and playback is not None
    assert perception.particles.shape == (100, 3)
    assert playback.particles.shape == (demo.poses().shape[0], 100, 3)
    assert np.isfinite(playback.particles).all()
    # the settled start stays close to what perception saw (same rope, same place)
    start_gap = np.linalg.norm(playback.particles[0] - perception.particles, axis=1)
    assert np.median(start_gap) < 0.02
    prov = demo.provenance()
    assert prov["perception"]["code_version"] and prov["playback"]["revision"] is None
    assert playback_is_current(demo)

    # nothing changed: a second run keeps both results
    again = process_demo(demo)
    assert not again.perceived and not again.played_back


def test_new_revision_makes_playback_stale(tiny_dataset: Dataset) -> None:
    demo = tiny_dataset.demo(tiny_dataset.demo_ids()[0])
    if read_playback(demo) is None:
        process_demo(demo)
    perception = read_perception(demo)
    moved = perception.particles + np.array([0.03, 0.0, 0.0])
    rev = demo.revisions().append(
        base=demo.revisions().latest_number(),
        author="test",
        edits=[{"op": "translate", "dx": 0.03}],
        skeleton=moved,
        crossings=[c.to_dict() for c in perception.crossings],
        particles=moved,
    )
    assert not playback_is_current(demo)
    summary = process_demo(demo)
    assert summary.played_back and not summary.perceived and summary.revision == rev.number
    shift = read_playback(demo).particles[0].mean(axis=0) - perception.particles.mean(axis=0)
    assert shift[0] == pytest.approx(0.03, abs=0.01)
