"""Demo store: writer round trip, lazy listing, id validation, all-or-nothing writes."""

from __future__ import annotations

import json
import multiprocessing as mp
from pathlib import Path

import numpy as np
import pytest
from data_helpers import (
    ROPE,
    make_cameras,
    make_poses,
    smooth_frames,
    snapshot_arrays,
    write_playback,
    write_snapshot_dir,
)

from core.data.conventions import validate_demo_id
from core.data.errors import DemoFormatError
from core.data.store import Dataset, DemoNotFoundError
from core.sim.derived import read_playback_particles


def _hidden_or_tmp(ds: Dataset) -> list[str]:
    return [p.name for p in ds.demos_dir.iterdir() if p.name.startswith(".")]


def test_create_open_and_round_trip(tmp_path: Path) -> None:
    ds = Dataset.create(tmp_path / "ds", "tiny", {"rope_a": ROPE})
    with pytest.raises(FileExistsError):
        Dataset.create(tmp_path / "ds", "tiny", {"rope_a": ROPE})
    poses = make_poses(6)
    frames = smooth_frames(6)
    demo = ds.add_demo(
        "demo_001",
        "rope_a",
        "train",
        "synthetic",
        poses,
        snapshot=snapshot_arrays(make_cameras(2)),
        wrist={"left": frames},
        ground_truth={"centerline": np.ones((7, 3)), "crossings": [{"s_over": 0.2}]},
        meta={"knot": "overhand"},
    )
    ds2 = Dataset.open(tmp_path / "ds")
    assert ds2.name == "tiny" and ds2.fps == 30 and ds2.ropes == {"rope_a": ROPE}
    assert ds2.splits == {"train": ["demo_001"]}
    d = ds2.demo("demo_001")
    assert d.meta.rope_id == "rope_a" and d.meta.n_frames == 6 and d.meta.source == "synthetic"
    assert d.meta.extra == {"knot": "overhand"}
    np.testing.assert_allclose(d.poses(), poses, atol=1e-12)
    np.testing.assert_allclose(d.times(), np.arange(6) / 30)
    np.testing.assert_allclose(d.actions()[:-1], poses[1:], atol=1e-12)
    np.testing.assert_allclose(d.actions()[-1], poses[-1], atol=1e-12)
    assert d.snapshot().camera_names == ["cam0", "cam1"]
    assert d.wrist_cameras() == ["left"]
    back = d.wrist_frames("left")
    assert back.shape == frames.shape and back.dtype == np.uint8
    assert np.abs(back.astype(int) - frames.astype(int)).mean() < 8  # lossy MP4, smooth frames
    np.testing.assert_array_equal(d.ground_truth("centerline"), np.ones((7, 3)))
    assert d.ground_truth("crossings") == [{"s_over": 0.2}]
    assert d.ground_truth("absent") is None
    assert demo.path == d.path


def test_snapshot_from_folder_is_validated_and_copied(tmp_path: Path) -> None:
    src = write_snapshot_dir(tmp_path / "capture")
    ds = Dataset.create(tmp_path / "ds", "tiny", {"rope_a": ROPE})
    d = ds.add_demo("a", "rope_a", "val", "real", make_poses(3), snapshot=src)
    assert (d.snapshot_dir / "cam1" / "mask.png").read_bytes() == (
        src / "cam1" / "mask.png"
    ).read_bytes()
    # a broken capture: error names the file, and no demo (or temp folder) is left behind
    (src / "cam0" / "depth.png").unlink()
    with pytest.raises(DemoFormatError) as err:
        ds.add_demo("b", "rope_a", "val", "real", make_poses(3), snapshot=src)
    assert err.value.file == str(src / "cam0" / "depth.png")
    assert "b" not in ds and _hidden_or_tmp(ds) == []
    assert Dataset.open(ds.path).splits == {"val": ["a"]}


@pytest.mark.parametrize(
    ("poses", "t", "reason"),
    [
        (np.full((4, 16), np.nan), None, "NaN"),
        (make_poses(4), np.array([0.0, 0.1, 0.05, 0.2]), "backwards"),
        (make_poses(4), np.array([0.0, 0.1, 0.1, 0.2]), "duplicated"),
        (make_poses(4)[:, :15], None, "(T, 16)"),
    ],
)
def test_bad_trajectory_writes_nothing(tmp_path: Path, poses, t, reason: str) -> None:
    ds = Dataset.create(tmp_path / "ds", "tiny", {"rope_a": ROPE})
    with pytest.raises(DemoFormatError) as err:
        ds.add_demo("x", "rope_a", "train", "real", poses, t=t)
    assert reason in err.value.reason and "teleop.npz" in err.value.file
    assert not (ds.demos_dir / "x").exists() and _hidden_or_tmp(ds) == []


def test_wrist_length_mismatch_writes_nothing(tmp_path: Path) -> None:
    ds = Dataset.create(tmp_path / "ds", "tiny", {"rope_a": ROPE})
    with pytest.raises(DemoFormatError, match="5 frames but the trajectory has 4") as err:
        ds.add_demo("x", "rope_a", "train", "real", make_poses(4), wrist={"left": smooth_frames(5)})
    assert err.value.file.endswith("left.mp4")
    assert len(ds) == 0 and _hidden_or_tmp(ds) == []


@pytest.fixture(scope="module")
def light_ds(tmp_path_factory) -> Dataset:
    from data_helpers import build_dataset

    return build_dataset(tmp_path_factory.mktemp("light") / "ds", wrist=False, playback=False)


@pytest.mark.parametrize("bad", ["../escape", "a/b", ".hidden", "", "x..y", "-x", "a\\b", "é"])
def test_demo_ids_are_validated(light_ds: Dataset, bad: str) -> None:
    with pytest.raises(ValueError, match="invalid demo id"):
        validate_demo_id(bad)
    with pytest.raises(ValueError):
        light_ds.demo(bad)
    with pytest.raises(ValueError):
        light_ds.add_demo(bad, "rope_a", "train", "real", make_poses(2))
    assert bad not in light_ds
    assert [p.name for p in light_ds.path.parent.rglob("*") if "escape" in p.name] == []


def test_unknown_demo_rope_and_duplicate(tiny_dataset: Dataset) -> None:
    with pytest.raises(DemoNotFoundError):
        tiny_dataset.demo("nope")
    with pytest.raises(ValueError, match="unknown rope"):
        tiny_dataset.add_demo("new", "rope_z", "train", "real", make_poses(2))
    with pytest.raises(FileExistsError):
        tiny_dataset.add_demo("d0", "rope_a", "train", "real", make_poses(2))
    d = tiny_dataset.add_demo("d0", "rope_a", "val", "real", make_poses(2), overwrite=True)
    assert d.meta.n_frames == 2 and d.meta.split == "val"
    assert tiny_dataset.splits["val"] == ["d0", "d1"] and "d0" not in tiny_dataset.splits["train"]


def test_listing_never_touches_images(tiny_dataset: Dataset, monkeypatch) -> None:
    import av
    import cv2

    def boom(*a, **k):
        raise AssertionError("listing decoded an image or video")

    monkeypatch.setattr(cv2, "imread", boom)
    monkeypatch.setattr(av, "open", boom)  # wrist videos are read through PyAV
    monkeypatch.setattr(np, "load", boom)
    infos = tiny_dataset.list_demos()
    assert [i.id for i in infos] == ["d0", "d1", "d2"]
    assert [i.id for i in tiny_dataset.list_demos("val")] == ["d1"]
    assert tiny_dataset.demo("d2").meta.split == "test"


def test_listing_skips_half_written_folders(tiny_dataset: Dataset) -> None:
    (tiny_dataset.demos_dir / ".tmp-d9-abc").mkdir()
    (tiny_dataset.demos_dir / "d9").mkdir()  # no meta.json: not a demo
    assert [i.id for i in tiny_dataset.list_demos()] == ["d0", "d1", "d2"]


def test_bad_meta_json_names_file(tiny_dataset: Dataset) -> None:
    f = tiny_dataset.demos_dir / "d1" / "meta.json"
    f.write_text(json.dumps({"id": "d1"}))
    with pytest.raises(DemoFormatError, match="rope_id") as err:
        tiny_dataset.list_demos()
    assert err.value.file == str(f)


def test_review_provenance_and_particles0(tiny_dataset: Dataset) -> None:
    d = tiny_dataset.demo("d0")
    assert d.review()["state"] == "unreviewed"
    d.set_review("reviewed", by="ana")
    assert d.review()["state"] == "reviewed" and d.review()["by"] == "ana"
    with pytest.raises(ValueError):
        d.set_review("maybe", by="ana")
    assert d.provenance()["playback"]["params"] == {"settle_seconds": 0.5}
    assert d.provenance()["playback"]["code_version"].startswith("ropetwin")
    # the initial particles (revision, else perception) are tested in tests/perception/test_derived
    d.revisions().append(None, "ana", [{"op": "move"}], np.zeros((3, 3)), [], np.ones((4, 3)))
    pb = write_playback(d, 8, 10, revision=1)
    np.testing.assert_array_equal(read_playback_particles(d), pb)


def test_set_teleop_and_snapshot_on_existing_demo(tmp_path: Path) -> None:
    ds = Dataset.create(tmp_path / "ds", "tiny", {"rope_a": ROPE})
    d = ds.add_demo("s", "rope_a", "train", "snapshot-import", None)
    assert d.meta.n_frames == 0 and not (d.path / "teleop.npz").exists()
    with pytest.raises(DemoFormatError, match="missing file"):
        d.poses()
    d.set_teleop(np.arange(5) / 30, make_poses(5))
    assert ds.demo("s").meta.n_frames == 5
    src = write_snapshot_dir(tmp_path / "cap")
    d.set_snapshot(src)
    assert d.snapshot().camera_names == ["cam0", "cam1"]
    with pytest.raises(FileExistsError):
        d.set_snapshot(src)


def _add_many(root: str, start: int) -> None:
    ds = Dataset.open(root)
    for i in range(start, start + 6):
        ds.add_demo(f"p{i:02d}", "rope_a", "train" if i % 2 else "val", "real", make_poses(2))


def test_concurrent_writers_lose_nothing(tmp_path: Path) -> None:
    ds = Dataset.create(tmp_path / "ds", "tiny", {"rope_a": ROPE})
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_add_many, args=(str(ds.path), s)) for s in (0, 6)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    ds.reload()
    assert len(ds) == 12
    assert sorted(ds.splits["train"] + ds.splits["val"]) == [f"p{i:02d}" for i in range(12)]


def test_cli_demos_lists_meta(light_ds: Dataset) -> None:
    from typer.testing import CliRunner

    from app.cli import app

    r = CliRunner().invoke(app, ["demos", str(light_ds.path), "--split", "val"])
    assert r.exit_code == 0, r.output
    assert r.output.splitlines() == ["d1\tval\trope_a\t8\tsynthetic", "1 demos"]
    r = CliRunner().invoke(app, ["demos", str(light_ds.path / "nope")])
    assert r.exit_code == 1 and "dataset.json: missing file" in r.output
