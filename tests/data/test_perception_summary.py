"""The demo list's perception summary: read once from perception.json, then from its small
cache, and read again whenever perception.json is replaced."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from core.data.store import SUMMARY_FILE, Dataset, PerceptionSummary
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
def demo(tiny_dataset: Dataset):
    return tiny_dataset.demo(tiny_dataset.list_demos()[0].id)


def test_summary_is_cached_and_follows_a_new_perception(demo, monkeypatch) -> None:
    assert demo.perception_summary() is None  # not processed yet
    _result([0.9, 0.4], ["ambiguous crossing"]).to_json(demo.derived_dir / "perception.json")
    first = demo.perception_summary()
    assert first == PerceptionSummary(["ambiguous crossing"], 2, 0.4)
    assert (demo.derived_dir / SUMMARY_FILE).exists()

    def no_full_read():
        raise AssertionError("perception.json parsed although the summary is current")

    monkeypatch.setattr(demo, "perception", no_full_read)
    assert demo.perception_summary() == first
    monkeypatch.undo()

    _result([], []).to_json(demo.derived_dir / "perception.json")  # reprocessed: stale cache
    assert demo.perception_summary() == PerceptionSummary([], 0, 1.0)


def test_a_broken_summary_is_rebuilt(demo) -> None:
    _result([0.8], []).to_json(demo.derived_dir / "perception.json")
    (demo.derived_dir / SUMMARY_FILE).write_text("{not json")
    assert demo.perception_summary() == PerceptionSummary([], 1, 0.8)
    doc = json.loads((demo.derived_dir / SUMMARY_FILE).read_text())
    assert doc["n_crossings"] == 1


def test_unwritable_cache_still_summarises(demo, monkeypatch) -> None:
    import core.data.store as store

    _result([0.6], ["w"]).to_json(demo.derived_dir / "perception.json")

    def full_disk(*_a, **_k) -> Path:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(store, "atomic_write_json", full_disk)
    assert demo.perception_summary() == PerceptionSummary(["w"], 1, 0.6)
    assert not (demo.derived_dir / SUMMARY_FILE).exists()
