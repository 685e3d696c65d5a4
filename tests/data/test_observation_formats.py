"""wrist/cameras.json and snapshots/<frame>/: written, read back, bad input refused whole."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from data_helpers import H, W, build_dataset, smooth_frames, write_snapshot_dir

from core.data.errors import DemoFormatError
from core.data.later_snapshots import (
    add_later_snapshot,
    later_snapshot_frames,
    read_later_snapshot,
)
from core.data.snapshot import SnapshotError
from core.data.wrist_cameras import (
    WristCamera,
    demo_wrist_cameras,
    import_wrist,
    parse_wrist_cameras,
    write_wrist_cameras,
)

K = np.array([[30.0, 0.0, W / 2], [0.0, 30.0, H / 2], [0.0, 0.0, 1.0]])


def _mount(y: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [0.0, y, -0.1]
    return T


def _cams() -> list[WristCamera]:
    return [WristCamera("left", "left", W, H, K, _mount(0.06)),
            WristCamera("right", "right", W, H, K, _mount(-0.06))]  # fmt: skip


def test_wrist_cameras_round_trip_and_world_pose(tmp_path: Path) -> None:
    write_wrist_cameras(tmp_path / "cameras.json", _cams())
    back = parse_wrist_cameras(tmp_path / "cameras.json")
    assert [(c.name, c.arm, c.width, c.height) for c in back] == [
        ("left", "left", W, H),
        ("right", "right", W, H),
    ]
    np.testing.assert_allclose(back[0].K, K)
    # gripper at (1, 2, 3) turned 90 deg about z: the mount offset (0, 0.06, -0.1) turns with it
    pose = np.array([1.0, 2.0, 3.0, 0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)])
    T = back[0].T_world_cam(pose)
    np.testing.assert_allclose(T[:3, 3], [1.0 - 0.06, 2.0, 3.0 - 0.1], atol=1e-12)
    assert back[1].arm_index == 1


@pytest.mark.parametrize(
    ("edit", "says"),
    [
        (lambda c: c.pop("K"), "missing key 'K'"),
        (lambda c: c.update(arm="middle"), "arm must be one of"),
        (lambda c: c.update(K=[[1, 0, 0], [0, 1, 0], [0, 1, 1]]), "last row"),
        (lambda c: c.update(T_gripper_cam=np.diag([1, 1, -1, 1]).tolist()), "T_gripper_cam"),
        (lambda c: c.update(width=0), "width"),
    ],
)
def test_bad_wrist_calibration_names_file_and_key(tmp_path: Path, edit, says) -> None:
    doc = {"frame": "gripper", "cameras": [c.to_dict() for c in _cams()]}
    edit(doc["cameras"][0])
    file = tmp_path / "cameras.json"
    file.write_text(json.dumps(doc))
    with pytest.raises(DemoFormatError, match=says) as err:
        parse_wrist_cameras(file)
    assert err.value.file == str(file)


def _wrist_folder(root: Path, frames: int) -> Path:
    from core.data.video import write_mp4

    root.mkdir(parents=True)
    for cam in _cams():
        write_mp4(root / f"{cam.name}.mp4", smooth_frames(frames), fps=30)
    write_wrist_cameras(root / "cameras.json", _cams())
    return root


def test_import_wrist_checks_streams_and_keeps_demo_on_error(tmp_path: Path) -> None:
    ds = build_dataset(tmp_path / "ds", wrist=False, playback=False, T=8)
    demo = ds.demo("d0")
    bad = _wrist_folder(tmp_path / "short", frames=5)
    with pytest.raises(DemoFormatError, match="5 frames but the trajectory has 8"):
        import_wrist(demo, bad)
    assert not (demo.path / "wrist").exists()
    assert not list(demo.path.glob(".tmp-wrist-*"))
    good = _wrist_folder(tmp_path / "good", frames=8)
    import_wrist(demo, good)
    assert [c.name for c in demo_wrist_cameras(demo.path)] == ["left", "right"]
    assert demo.wrist_frames("left").shape == (8, H, W, 3)
    with pytest.raises(FileExistsError):
        import_wrist(demo, good)


def test_later_snapshot_added_at_frame_and_validated(tmp_path: Path) -> None:
    ds = build_dataset(tmp_path / "ds", wrist=False, playback=False, T=8)
    demo = ds.demo("d1")
    snap = write_snapshot_dir(tmp_path / "snap")
    add_later_snapshot(demo, snap, 5)
    assert later_snapshot_frames(demo.path) == [5]
    assert read_later_snapshot(demo.path, 5).camera_names == ["cam0", "cam1"]
    with pytest.raises(FileExistsError):
        add_later_snapshot(demo, snap, 5)
    with pytest.raises(DemoFormatError, match="outside the demo's trajectory"):
        add_later_snapshot(demo, snap, 8)
    broken = write_snapshot_dir(tmp_path / "broken")
    (broken / "cam1" / "depth.png").write_bytes(b"not a png")
    with pytest.raises(SnapshotError, match="not a PNG") as err:
        add_later_snapshot(demo, broken, 6)
    assert err.value.file.endswith("cam1/depth.png")
    assert later_snapshot_frames(demo.path) == [5]  # nothing half-written
    assert not list((demo.path / "snapshots").glob(".tmp-*"))


def test_import_wrist_cli(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from app.cli import app

    ds = build_dataset(tmp_path / "ds", wrist=False, playback=False, T=8)
    bad = _wrist_folder(tmp_path / "bad", frames=8)
    doc = json.loads((bad / "cameras.json").read_text())
    doc["cameras"][1]["arm"] = "third"
    (bad / "cameras.json").write_text(json.dumps(doc))
    args = ["--dataset", str(ds.path), "--demo", "d2"]
    res = CliRunner().invoke(app, ["import-wrist", str(bad), *args])
    assert res.exit_code == 1 and "cameras.json" in res.output and "arm must be" in res.output
    assert not (ds.demo("d2").path / "wrist").exists()
    good = _wrist_folder(tmp_path / "good", frames=8)
    res = CliRunner().invoke(app, ["import-wrist", str(good), *args])
    assert res.exit_code == 0, res.output
    assert len(demo_wrist_cameras(ds.demo("d2").path)) == 2


def test_later_snapshot_copy_failing_midway_leaves_nothing(tmp_path: Path, monkeypatch) -> None:
    import core.data.snapshot as store

    ds = build_dataset(tmp_path / "ds", wrist=False, playback=False, T=8)
    demo = ds.demo("d0")
    real_copy = store.copy_snapshot

    def copy_then_fail(snap, dest):  # the disk fills up half-way through the copy
        real_copy(snap, dest)
        raise OSError("No space left on device")

    monkeypatch.setattr(store, "copy_snapshot", copy_then_fail)
    with pytest.raises(OSError, match="No space"):
        add_later_snapshot(demo, write_snapshot_dir(tmp_path / "snap"), 3)
    assert later_snapshot_frames(demo.path) == []
    assert not [p for p in (demo.path / "snapshots").iterdir()]
