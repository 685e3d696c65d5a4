"""Rope parameter versions: append-only, dataset.json names the current one, a crash mid-write
leaves the previous version current, bad input changes nothing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import core.data.store as store
from core.data.rope_params import ROPE_PRESETS
from core.data.rope_versions import RopeVersionError, version_path
from core.data.store import Dataset

NOMINAL = ROPE_PRESETS["rope_a"]


def _snapshot(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


@pytest.fixture
def ds(tmp_path: Path) -> Dataset:
    return Dataset.create(
        tmp_path / "ds", ropes={"rope_a": NOMINAL, "rope_b": ROPE_PRESETS["rope_b"]}
    )


def test_versions_are_append_only_and_dataset_json_names_the_current_one(ds: Dataset) -> None:
    assert ds.rope_version("rope_a") == 0 and ds.rope_params("rope_a") == NOMINAL
    v1 = ds.add_rope_version("rope_a", NOMINAL.with_(bend_stiffness=3e-4), info={"note": "fit 1"})
    first = version_path(ds.path, "rope_a", 1).read_bytes()
    v2 = ds.add_rope_version("rope_a", NOMINAL.with_(friction=0.4), source="manual")
    assert (v1.number, v2.number, v2.base) == (1, 2, 1)
    assert version_path(ds.path, "rope_a", 1).read_bytes() == first  # never rewritten
    back = Dataset.open(ds.path)
    assert json.loads((ds.path / "dataset.json").read_text())["rope_versions"] == {"rope_a": 2}
    assert back.rope_params("rope_a").friction == 0.4
    assert back.rope_params("rope_a", 1).bend_stiffness == 3e-4
    assert back.rope_params("rope_a", 0) == NOMINAL  # the nominal one is kept
    assert back.ropes["rope_a"] == NOMINAL.to_dict()
    assert [v.number for v in back.rope_versions("rope_a")] == [0, 1, 2]
    assert [v.source for v in back.rope_versions("rope_a")] == ["nominal", "fit-rope", "manual"]
    assert back.rope_version("rope_b") == 0  # other ropes untouched
    back.set_rope_version("rope_a", 0)
    assert Dataset.open(ds.path).rope_params("rope_a") == NOMINAL
    # a demo of the rope reads the current version
    demo = back.add_demo("d0", "rope_a", "train", "synthetic", None)
    back.set_rope_version("rope_a", 1)
    assert demo.rope_params().bend_stiffness == 3e-4


def test_a_crash_while_making_a_version_current_leaves_the_previous_one(ds, monkeypatch) -> None:
    ds.add_rope_version("rope_a", NOMINAL.with_(friction=0.5))
    real = store.atomic_write_json

    def crash(path, obj, *a, **kw):
        if Path(path).name == "dataset.json":
            raise OSError("disk full (simulated crash)")
        return real(path, obj, *a, **kw)

    monkeypatch.setattr(store, "atomic_write_json", crash)
    with pytest.raises(OSError, match="simulated"):
        ds.add_rope_version("rope_a", NOMINAL.with_(friction=0.3))
    monkeypatch.undo()
    back = Dataset.open(ds.path)
    assert back.rope_version("rope_a") == 1 and back.rope_params("rope_a").friction == 0.5
    # the written-but-never-current file is a version one may still pick; nothing is lost
    assert back.rope_params("rope_a", 2).friction == 0.3


def test_a_crash_while_writing_the_version_file_changes_nothing(ds, monkeypatch) -> None:
    import core.data.rope_versions as rv

    before = _snapshot(ds.path)

    def crash(*a, **kw):
        raise OSError("killed (simulated crash)")

    monkeypatch.setattr(rv, "atomic_write_json", crash)
    with pytest.raises(OSError, match="simulated"):
        ds.add_rope_version("rope_a", NOMINAL.with_(friction=0.3))
    monkeypatch.undo()
    after = {k: v for k, v in _snapshot(ds.path).items() if not k.endswith(".lock")}
    assert after == before
    assert Dataset.open(ds.path).rope_version("rope_a") == 0


def test_bad_input_is_a_clear_error_and_changes_nothing(ds: Dataset) -> None:
    before = _snapshot(ds.path)
    with pytest.raises(KeyError, match="unknown rope id 'rope_z'"):
        ds.add_rope_version("rope_z", NOMINAL)
    with pytest.raises(RopeVersionError, match=r"friction = 5 outside \[0.05, 2\]"):
        ds.add_rope_version("rope_a", NOMINAL.with_(friction=5.0))
    with pytest.raises(RopeVersionError, match="mass_per_m = 3 outside"):
        ds.add_rope_version("rope_a", NOMINAL.with_(mass_per_m=3.0))
    with pytest.raises(RopeVersionError, match="has no version 7"):
        ds.set_rope_version("rope_a", 7)
    with pytest.raises(RopeVersionError, match="has no version 3"):
        ds.rope_params("rope_a", 3)
    assert _snapshot(ds.path) == before
    # a hand-edited dataset.json naming a negative version is refused on open
    doc = json.loads((ds.path / "dataset.json").read_text())
    doc["rope_versions"] = {"rope_a": -1}
    (ds.path / "dataset.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="dataset.json"):
        Dataset.open(ds.path)
