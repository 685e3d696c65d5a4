"""derived/perception.json keeps the fused cloud in `perception.cloud.npz` beside it; results
written before (the cloud as JSON lists) still read; a missing or broken cloud file is named."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from core.perception.errors import PerceptionError
from core.perception.result import Diagnostics, PerceptionResult, PointCloud, cloud_path
from core.perception.skeleton import Crossing, Skeleton


def _result(n_cloud: int = 4000) -> PerceptionResult:
    rng = np.random.default_rng(0)
    particles = np.cumsum(rng.normal(0, 0.01, (100, 3)), axis=0)
    cloud = PointCloud(rng.uniform(-0.5, 0.5, (n_cloud, 3)), rng.uniform(0, 1, (n_cloud, 3)))
    crossing = Crossing(0.3, 0.7, particles[30], 0.8)
    diag = Diagnostics({"fuse": 1.5}, ["ambiguous over/under"], {"n": 3})
    return PerceptionResult(particles, [crossing], Skeleton(particles, [crossing]), cloud, diag)


def test_cloud_is_stored_as_npz_beside_the_json(tmp_path: Path) -> None:
    res = _result()
    path = res.to_json(tmp_path / "perception.json")
    npz = cloud_path(path)
    assert npz.name == "perception.cloud.npz" and npz.exists()
    doc = json.loads(path.read_text())
    assert doc["cloud"] == {"file": "perception.cloud.npz", "n_points": 4000}
    assert path.stat().st_size < 20_000  # the arrays are not in the JSON
    back = PerceptionResult.from_json(path)
    np.testing.assert_allclose(back.cloud.points, res.cloud.points, atol=1e-7)  # float32
    np.testing.assert_allclose(back.cloud.colours, res.cloud.colours, atol=1e-7)
    np.testing.assert_array_equal(back.particles, res.particles)
    assert back.diagnostics.warnings == res.diagnostics.warnings
    assert [c.to_dict() for c in back.crossings] == [c.to_dict() for c in res.crossings]


def test_results_with_the_cloud_as_json_lists_still_read(tmp_path: Path) -> None:
    res = _result(50)
    old = tmp_path / "perception.json"
    old.write_text(json.dumps(res.to_dict()))  # the layout before the npz
    assert not cloud_path(old).exists()
    back = PerceptionResult.from_json(old)
    np.testing.assert_allclose(back.cloud.points, res.cloud.points, atol=1e-5)  # rounded to 5
    np.testing.assert_allclose(back.cloud.colours, res.cloud.colours, atol=1e-3)


def test_missing_or_broken_cloud_is_named(tmp_path: Path) -> None:
    path = _result(10).to_json(tmp_path / "perception.json")
    npz = cloud_path(path)
    npz.write_bytes(b"PK\x03\x04 broken")
    with pytest.raises(PerceptionError, match="perception.cloud.npz.*cannot read the cloud"):
        PerceptionResult.from_json(path)
    npz.unlink()
    with pytest.raises(PerceptionError, match="perception.cloud.npz"):
        PerceptionResult.from_json(path)
    npz.write_bytes(_result(12).cloud.to_npz_bytes())
    with pytest.raises(PerceptionError, match="the result says \\(10, 3\\)"):
        PerceptionResult.from_json(path)
    doc = json.loads(path.read_text())
    doc["cloud"]["file"] = "../../etc/passwd"
    path.write_text(json.dumps(doc))
    with pytest.raises(PerceptionError, match="cloud.file must be"):
        PerceptionResult.from_json(path)
