"""A demo's derived perception (core.perception.derived): the demo list's summary is read once
from perception.json, then from its small cache, and read again whenever perception.json is
replaced; the initial rope is the latest revision's, else perception's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from core.data.errors import DemoFormatError
from core.data.store import Dataset
from core.perception import derived
from core.perception.derived import (
    SUMMARY_FILE,
    PerceptionSummary,
    initial_particles,
    perception_summary,
    read_perception,
)
from core.perception.result import Crossing, Diagnostics, PerceptionResult, PointCloud
from core.perception.skeleton import Skeleton


def _result(conf: list[float], warnings: list[str]) -> PerceptionResult:
    nodes = np.c_[np.linspace(0, 1, 40), np.zeros(40), np.zeros(40)]
    crossings = [Crossing(0.2, 0.7, np.zeros(3), c) for c in conf]
    return PerceptionResult(
        particles=nodes[::4],
        crossings=crossings,
        skeleton=Skeleton(nodes=nodes, crossings=crossings),
        cloud=PointCloud(np.zeros((5, 3)), np.zeros((5, 3))),
        diagnostics=Diagnostics(warnings=warnings),
    )


@pytest.fixture
def demo(tmp_path: Path):
    ds = Dataset.create(tmp_path / "ds", "tiny", {"rope_a": {"length": 1.0}})
    poses = np.zeros((5, 16))
    poses[:, [6, 14]] = 1.0
    return ds.add_demo("d0", "rope_a", "train", "synthetic", poses)


def test_summary_is_cached_and_follows_a_new_perception(demo, monkeypatch) -> None:
    assert perception_summary(demo) is None  # not processed yet
    _result([0.9, 0.4], ["ambiguous crossing"]).to_json(demo.derived_dir / "perception.json")
    first = perception_summary(demo)
    assert first == PerceptionSummary(["ambiguous crossing"], 2, 0.4)
    assert (demo.derived_dir / SUMMARY_FILE).exists()

    def no_full_read():
        raise AssertionError("perception.json parsed although the summary is current")

    monkeypatch.setattr(derived, "read_perception", no_full_read)
    assert perception_summary(demo) == first
    monkeypatch.undo()

    _result([], []).to_json(demo.derived_dir / "perception.json")  # reprocessed: stale cache
    assert perception_summary(demo) == PerceptionSummary([], 0, 1.0)


def test_a_broken_summary_is_rebuilt(demo) -> None:
    _result([0.8], []).to_json(demo.derived_dir / "perception.json")
    (demo.derived_dir / SUMMARY_FILE).write_text("{not json")
    assert perception_summary(demo) == PerceptionSummary([], 1, 0.8)
    doc = json.loads((demo.derived_dir / SUMMARY_FILE).read_text())
    assert doc["n_crossings"] == 1


def test_unwritable_cache_still_summarises(demo, monkeypatch) -> None:
    _result([0.6], ["w"]).to_json(demo.derived_dir / "perception.json")

    def full_disk(*_a, **_k) -> Path:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(derived, "atomic_write_json", full_disk)
    assert perception_summary(demo) == PerceptionSummary(["w"], 1, 0.6)
    assert not (demo.derived_dir / SUMMARY_FILE).exists()


def test_initial_particles_prefer_the_latest_revision(demo) -> None:
    with pytest.raises(DemoFormatError, match="no revision and no perception"):
        initial_particles(demo)
    res = _result([0.9], [])
    res.to_json(demo.derived_dir / "perception.json")
    np.testing.assert_array_equal(initial_particles(demo), res.particles)
    np.testing.assert_array_equal(read_perception(demo).particles, res.particles)
    demo.revisions().append(None, "ana", [{"op": "move"}], np.zeros((3, 3)), [], np.ones((4, 3)))
    np.testing.assert_array_equal(initial_particles(demo), np.ones((4, 3)))


def test_a_broken_perception_names_its_file(demo) -> None:
    (demo.derived_dir).mkdir(parents=True, exist_ok=True)
    (demo.derived_dir / "perception.json").write_text("[1, 2]")
    with pytest.raises(DemoFormatError) as err:
        read_perception(demo)
    assert err.value.file == str(demo.derived_dir / "perception.json")
