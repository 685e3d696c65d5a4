"""Drift of a real (tiny) synthetic demo: `ropetwin process` writes derived/drift.json,
`ropetwin drift` prints it, and a snapshot imported at frame N shows up in it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from app.cli import app
from core.data.later_snapshots import later_snapshot_frames
from core.data.store import Dataset
from core.sim.derived import read_playback

TINY = dict(
    snapshot_size=(320, 240),
    n_views=3,
    wrist_size=(64, 64),
    duration_scale=0.45,
    settle_seconds=0.3,
)


@pytest.fixture(scope="module")
def processed(tmp_path_factory) -> Dataset:
    from core.pipeline import process_dataset
    from core.synth.generate import generate_dataset

    out = tmp_path_factory.mktemp("drift") / "tiny"
    ds = generate_dataset(out, "sample", n_demos=1, progress=False, **TINY)
    (outcome,) = process_dataset(ds, progress=False).values()
    assert outcome.ok, outcome.traceback
    return ds


def test_process_measures_drift_against_every_observation(processed: Dataset) -> None:
    from core.data.wrist_cameras import demo_wrist_cameras
    from core.fidelity.drift import drift_is_current, read_drift

    demo = processed.demo(processed.demo_ids()[0])
    cams = demo_wrist_cameras(demo.path)
    assert [c.name for c in cams] == ["left", "right"] and cams[0].width == 64
    frames = later_snapshot_frames(demo.path)
    assert frames, "the generator renders a snapshot after each release"
    doc = read_drift(demo)
    T = demo.meta.n_frames
    assert [r["frame"] for r in doc["snapshots"]] == frames
    for row in doc["snapshots"]:
        assert 0.0 <= row["mean_m"] <= row["max_m"] < 0.5
        assert set(row["overunder_seen"]) <= {"O", "U"} and isinstance(row["overunder_agree"], bool)
        assert row["perceived_vs_truth_mean_m"] < 0.05  # what the later snapshot measure can see
    w = doc["wrist"]
    assert w["frames"] == list(range(T)) and set(w["cameras"]) == {"left", "right"}
    ious = [v for v in w["iou"] if v is not None]
    assert len(ious) > T // 2 and all(0.0 <= v <= 1.0 for v in ious)
    truth = np.array(doc["truth"]["mean_m"])
    assert truth.shape == (T,) and np.isfinite(truth).all()
    s = doc["summary"]
    assert s["truth_last_m"] == pytest.approx(truth[-1]) and s["snapshots"] == len(frames)
    assert drift_is_current(demo)
    # the twin started where perception put the rope: frame 0 is close to the truth
    assert truth[0] < 0.02


def test_drift_cli_prints_the_table_and_details(processed: Dataset, tmp_path: Path) -> None:
    demo_id = processed.demo_ids()[0]
    res = CliRunner().invoke(
        app, ["drift", str(processed.path), "--demo", demo_id, "--plot", str(tmp_path / "d.png")]
    )
    assert res.exit_code == 0, res.output
    assert demo_id in res.output and "snapshot at frame" in res.output
    assert "wrist left: IoU mean" in res.output and (tmp_path / "d.png").stat().st_size > 1000
    res = CliRunner().invoke(app, ["drift", str(processed.path), "--demo", "nope"])
    assert res.exit_code == 1 and "nope" in res.output


def _render_world_snapshot(demo, frame: int, out: Path) -> Path:
    from core.synth.render import default_wrist_cameras, render_snapshot
    from core.synth.wrist import gripper_meshes

    world = demo.ground_truth("world_particles")[frame].astype(np.float64)
    rope = demo.ground_truth("world_rope")
    pb = read_playback(demo)  # grippers as commanded (the teleop), where they were at `frame`
    cams = default_wrist_cameras(3, 320, 240, center=np.r_[world[:, :2].mean(0), 0.0])
    grippers = gripper_meshes(pb.gripper_poses[frame], pb.openness[frame])
    return render_snapshot(out, world, rope["radius"], rope["colour"], cams, None, grippers)


def test_import_snapshot_at_frame_validates_and_shows_in_drift(processed, tmp_path) -> None:
    demo = processed.demo(processed.demo_ids()[0])
    frame = 5
    assert frame not in later_snapshot_frames(demo.path)
    snap = _render_world_snapshot(demo, frame, tmp_path / "snap")
    runner = CliRunner()
    # a broken copy first: clear error naming the file, nothing saved
    bad = tmp_path / "bad"
    shutil.copytree(snap, bad)
    doc = json.loads((bad / "cameras.json").read_text())
    del doc["cameras"][1]["K"]
    (bad / "cameras.json").write_text(json.dumps(doc))
    args = ["import-snapshot", "--dataset", str(processed.path), "--demo", demo.id]
    res = runner.invoke(app, [*args[:1], str(bad), *args[1:], "--frame", str(frame)])
    assert res.exit_code == 1 and "cameras.json" in res.output and "'K'" in res.output
    assert frame not in later_snapshot_frames(demo.path)
    res = runner.invoke(app, [*args[:1], str(snap), *args[1:], "--frame", "100000"])
    assert res.exit_code == 1 and "outside the demo's trajectory" in res.output
    res = runner.invoke(app, [*args[:1], str(snap), *args[1:], "--frame", str(frame)])
    assert res.exit_code == 0, res.output
    assert frame in later_snapshot_frames(demo.path)
    res = runner.invoke(app, ["drift", str(processed.path), "--demo", demo.id])
    assert res.exit_code == 0, res.output
    assert f"snapshot at frame {frame}:" in res.output  # drift was stale and measured again
    from core.fidelity.drift import read_drift

    row = next(r for r in read_drift(demo)["snapshots"] if r["frame"] == frame)
    assert row["perceived_vs_truth_mean_m"] < 0.02  # a clean rope early in the demo


def test_wrist_projector_gives_the_drift_view_images(processed: Dataset) -> None:
    from core.fidelity.drift import WristProjector, read_drift
    from core.fidelity.wrist import mask_iou

    demo = processed.demo(processed.demo_ids()[0])
    view = WristProjector(demo)
    assert view.cameras == ["left", "right"]
    doc = read_drift(demo)
    for cam in view.cameras:
        ious = doc["wrist"]["cameras"][cam]["iou"]
        f = next(i for i, v in enumerate(ious) if v is not None)
        got = view.frame(cam, f)
        assert got["rgb"].shape == (64, 64, 3) and got["twin_rope"].shape == (64, 64)
        assert not (got["twin_rope"] & got["twin_gripper"]).any()
        # the same masks as drift.json measured at that frame
        assert mask_iou(got["twin_rope"], got["seen"]) == pytest.approx(ious[f], abs=1e-9)
    with pytest.raises(KeyError):
        view.frame("top", 0)
