"""Snapshot folder format: round trip and every malformed-input error."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from data_helpers import make_cameras, snapshot_arrays, write_snapshot_dir

from core.data.errors import DemoFormatError
from core.data.snapshot import SnapshotError, read_snapshot, write_snapshot


def test_round_trip(tmp_path: Path) -> None:
    a = snapshot_arrays(make_cameras(2))
    write_snapshot(tmp_path / "s", a["cameras"], a["rgb"], a["depth_m"], a["mask"])
    snap = read_snapshot(tmp_path / "s")
    assert snap.camera_names == ["cam0", "cam1"]
    for cam in a["cameras"]:
        got = snap.camera(cam.name)
        np.testing.assert_allclose(got.K, cam.K)
        np.testing.assert_allclose(got.T_world_cam, cam.T_world_cam)
        assert got.depth_scale == 1000.0
        np.testing.assert_array_equal(snap.rgb(cam.name), a["rgb"][cam.name])
        d = snap.depth(cam.name)
        assert d.dtype == np.float32 and d.shape == (cam.height, cam.width)
        assert d[0, 0] == 0.0  # no measurement stays 0
        np.testing.assert_allclose(d, a["depth_m"][cam.name], atol=0.5e-3 + 1e-6)
        np.testing.assert_array_equal(snap.mask(cam.name), a["mask"][cam.name])
        np.testing.assert_allclose(got.T_cam_world @ got.T_world_cam, np.eye(4), atol=1e-12)


def test_mask_optional_and_extra_keys_ignored(tmp_path: Path) -> None:
    a = snapshot_arrays(make_cameras(1))
    write_snapshot(tmp_path / "s", a["cameras"], a["rgb"], a["depth_m"], None)
    doc = json.loads((tmp_path / "s" / "cameras.json").read_text())
    doc["rig"] = "lab-2"
    doc["cameras"][0]["serial"] = "123"
    (tmp_path / "s" / "cameras.json").write_text(json.dumps(doc))
    snap = read_snapshot(tmp_path / "s")
    assert snap.mask("cam0") is None and not snap.has_masks()


def _edit_cameras(root: Path, fn) -> None:
    doc = json.loads((root / "cameras.json").read_text())
    fn(doc)
    (root / "cameras.json").write_text(json.dumps(doc))


def _singular(doc):
    doc["cameras"][0]["T_world_cam"] = [[1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]


def _nan_pose(doc):
    doc["cameras"][1]["T_world_cam"][0][3] = float("nan")


def _scaled(doc):
    doc["cameras"][0]["T_world_cam"][0][0] = 2.0


def _no_k(doc):
    del doc["cameras"][0]["K"]


def _bad_k(doc):
    doc["cameras"][0]["K"] = [[1, 0], [0, 1]]


def _dup(doc):
    doc["cameras"][1]["name"] = "cam0"


def _traversal(doc):
    doc["cameras"][0]["name"] = "../evil"


def _width(doc):
    doc["cameras"][0]["width"] = 0


@pytest.mark.parametrize(
    ("edit", "reason"),
    [
        (_singular, "not invertible"),
        (_nan_pose, "NaN"),
        (_scaled, "not orthonormal"),
        (_no_k, "missing key 'K'"),
        (_bad_k, "K must be 3x3"),
        (_dup, "duplicate camera names"),
        (_traversal, "not a valid camera/folder name"),
        (_width, "width must be a positive integer"),
    ],
)
def test_bad_cameras_json(tmp_path: Path, edit, reason: str) -> None:
    root = write_snapshot_dir(tmp_path / "s")
    _edit_cameras(root, edit)
    with pytest.raises(SnapshotError) as err:
        read_snapshot(root)
    assert err.value.file == str(root / "cameras.json")
    assert reason in err.value.reason
    assert isinstance(err.value, DemoFormatError)


def test_invalid_json_and_missing_cameras_json(tmp_path: Path) -> None:
    root = write_snapshot_dir(tmp_path / "s")
    (root / "cameras.json").write_text("{not json")
    with pytest.raises(SnapshotError, match="invalid JSON"):
        read_snapshot(root)
    (root / "cameras.json").unlink()
    with pytest.raises(SnapshotError, match="missing file") as err:
        read_snapshot(root)
    assert err.value.file.endswith("cameras.json")


def test_missing_image(tmp_path: Path) -> None:
    root = write_snapshot_dir(tmp_path / "s")
    (root / "cam1" / "depth.png").unlink()
    with pytest.raises(SnapshotError, match="missing file") as err:
        read_snapshot(root)
    assert err.value.file == str(root / "cam1" / "depth.png")


def test_8bit_depth(tmp_path: Path) -> None:
    root = write_snapshot_dir(tmp_path / "s")
    cv2.imwrite(str(root / "cam0" / "depth.png"), np.full((24, 32), 100, np.uint8))
    with pytest.raises(SnapshotError, match="16-bit") as err:
        read_snapshot(root)
    assert err.value.file == str(root / "cam0" / "depth.png")
    assert "8-bit" in err.value.reason


def test_wrong_size_depth_and_rgb(tmp_path: Path) -> None:
    root = write_snapshot_dir(tmp_path / "s")
    cv2.imwrite(str(root / "cam1" / "depth.png"), np.zeros((20, 32), np.uint16))
    with pytest.raises(SnapshotError, match="32x20 but cameras.json says 32x24") as err:
        read_snapshot(root)
    assert err.value.file == str(root / "cam1" / "depth.png")
    root = write_snapshot_dir(tmp_path / "s2")
    cv2.imwrite(str(root / "cam0" / "rgb.png"), np.zeros((24, 31, 3), np.uint8))
    with pytest.raises(SnapshotError, match="rgb image is 31x24") as err:
        read_snapshot(root)


def test_not_a_png(tmp_path: Path) -> None:
    root = write_snapshot_dir(tmp_path / "s")
    (root / "cam0" / "rgb.png").write_bytes(b"JFIF garbage")
    with pytest.raises(SnapshotError, match="not a PNG"):
        read_snapshot(root)


def test_write_snapshot_validates_before_writing(tmp_path: Path) -> None:
    a = snapshot_arrays(make_cameras(2))
    a["depth_m"]["cam1"] = np.zeros((5, 5))
    with pytest.raises(SnapshotError, match="depth must be"):
        write_snapshot(tmp_path / "s", a["cameras"], a["rgb"], a["depth_m"], a["mask"])
    assert not (tmp_path / "s").exists()


def _depth_8bit(root: Path) -> Path:
    cv2.imwrite(str(root / "cam1" / "depth.png"), np.full((24, 32), 9, np.uint8))
    return root / "cam1" / "depth.png"


def _depth_small(root: Path) -> Path:
    cv2.imwrite(str(root / "cam0" / "depth.png"), np.zeros((12, 16), np.uint16))
    return root / "cam0" / "depth.png"


def _pose_singular(root: Path) -> Path:
    _edit_cameras(root, _singular)
    return root / "cameras.json"


def _missing_rgb(root: Path) -> Path:
    (root / "cam0" / "rgb.png").unlink()
    return root / "cam0" / "rgb.png"


@pytest.mark.parametrize("defect", [_depth_8bit, _depth_small, _pose_singular, _missing_rgb])
def test_import_snapshot_refuses_and_writes_nothing(tmp_path: Path, defect) -> None:
    from typer.testing import CliRunner

    from app.cli import app
    from core.data.store import Dataset

    ds = Dataset.create(tmp_path / "ds", "tiny", {"rope_a": {"length": 1.0}})
    before = sorted(str(p.relative_to(ds.path)) for p in ds.path.rglob("*"))
    root = write_snapshot_dir(tmp_path / "cap")
    bad_file = defect(root)
    r = CliRunner().invoke(
        app, ["import-snapshot", str(root), "--dataset", str(ds.path), "--demo", "cap1"]
    )
    assert r.exit_code == 1
    assert str(bad_file) in r.output.replace("\n", "")
    assert sorted(str(p.relative_to(ds.path)) for p in ds.path.rglob("*")) == before
