"""The service's chunk series: memory (bounded) -> the run's stored series -> computed here;
what a new revision recomputes and stores (the compare template's tiny runs)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from app.server import service as service_module
from app.server.service import RAW, InspectorService
from core.policy.series_store import SeriesStore


@pytest.fixture
def ds(compare_template: Path, tmp_path: Path) -> Path:
    out = tmp_path / "ds"
    shutil.copytree(compare_template, out)
    return out


def _series(service: InspectorService, run: str, demo: str, rev=None):
    job = service.chunk_series(run, demo, rev)
    assert job.wait(300) and job.state == "done", job.error
    return job.result


def _mtimes(store: SeriesStore) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in store.dir.glob("*.npz")}


def test_the_cache_is_bounded_by_memory_and_evicts_the_least_recent(ds, monkeypatch):
    one = SeriesStore(ds / "runs" / "tiny-particles")
    size = int(np.load(one.dir / "demo_000.npz")["chunks"].nbytes)
    monkeypatch.setattr(service_module, "SERIES_CACHE_BYTES", int(size * 1.6))
    service = InspectorService(ds)
    before = _mtimes(one)
    a = _series(service, "tiny-particles", "demo_000")
    assert len(service.series_cache) == 1
    _series(service, "tiny-particles", "demo_001")
    keys = list(service.series_cache.keys())
    assert len(keys) == 1 and keys[0][2] == "demo_001"  # demo_000 evicted
    assert service.series_cache.currsize <= service.series_cache.maxsize
    back = _series(service, "tiny-particles", "demo_000")
    assert back.origin == "stored" and back is not a  # read again from the run, not computed
    np.testing.assert_array_equal(back.chunks, a.chunks)
    assert _mtimes(one) == before


def test_the_default_bound_holds_many_series():
    service_bytes = service_module.SERIES_CACHE_BYTES
    long_series = 1800 * 20 * 16 * 4 + 2 * 1800 * 8  # a 60 s demo, k = 20
    assert 50 <= service_bytes // long_series <= 500


def test_a_new_revision_recomputes_and_stores_only_the_particle_series(ds):
    service = InspectorService(ds)
    part = SeriesStore(ds / "runs" / "tiny-particles")
    vis = SeriesStore(ds / "runs" / "tiny-vision")
    old = _series(service, "tiny-particles", "demo_000")
    assert old.origin == "stored"
    before = {"p": _mtimes(part), "v": _mtimes(vis)}
    res = service.submit_corrections(
        "demo_000", None, "t", [{"op": "flip", "crossing": 0}], rebuild=True
    )
    assert res["revision"] == 1
    new = _series(service, "tiny-particles", "demo_000")  # waits for the rebuilt playback
    assert new.origin == "computed" and not np.allclose(new.chunks, old.chunks)
    after = _mtimes(part)
    assert [n for n in after if after[n] != before["p"][n]] == ["demo_000.npz"]
    assert part.index()["demos"]["demo_000"]["revision"] == 1
    v = _series(service, "tiny-vision", "demo_000")
    assert v.origin == "stored" and _mtimes(vis) == before["v"]  # the cameras saw the same
    # The raw perception's series (an older state) is computed, kept in memory, not stored.
    raw = _series(service, "tiny-particles", "demo_000", RAW)
    assert raw.origin == "computed" and raw.complete and _mtimes(part) == after
    # A fresh service (another server) finds the new revision's series stored.
    again = _series(InspectorService(ds), "tiny-particles", "demo_000")
    assert again.origin == "stored"
    np.testing.assert_array_equal(again.chunks, new.chunks)
