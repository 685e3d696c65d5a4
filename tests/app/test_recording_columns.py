"""The Rerun recording is sent by columns (issue 20 item 1): one `send_columns` call per
entity, not log calls per frame, and what rerun's own reader gets back is what was logged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.rrd_reader import by_frame, read_rrd


@pytest.fixture
def recorded(dataset: Path, tmp_path: Path, monkeypatch):
    """The demo recorded with a vision series computed for its first 17 frames; the number
    of per-call `log`s made while doing it."""
    import rerun as rr

    from app.server.compare import ChunkSeries
    from app.ui.recording import record_demo
    from core.data.store import Dataset

    demo = Dataset.open(dataset).demo("demo_000")
    n = len(demo.poses())
    rng = np.random.default_rng(0)
    have = np.arange(n) < 17
    series = ChunkSeries(
        "run", "vision", rng.normal(size=(n, 20, 16)), np.zeros(n), np.zeros(n), have
    )
    calls = {"log": 0}
    real = rr.RecordingStream.log

    def counted(self, *a, **k):
        calls["log"] += 1
        return real(self, *a, **k)

    monkeypatch.setattr(rr.RecordingStream, "log", counted)
    out = record_demo(demo, tmp_path / "demo.rrd", series={"vision": series})
    return demo, series, read_rrd(out), calls["log"]


def test_recording_reads_back_as_logged(recorded) -> None:
    from app.server.compare import human_chunk
    from app.ui import style
    from core.data.conventions import FPS
    from core.sim.derived import read_playback

    demo, series, rec, _ = recorded
    pb, poses = read_playback(demo), demo.poses()
    n = len(pb.particles)
    rope_rows = sorted(rec["/world/rope"], key=lambda r: r["frame"])
    assert [r["frame"] for r in rope_rows] == list(range(n))
    times = [r["time"] for r in rope_rows]
    np.testing.assert_allclose(
        [t.total_seconds() if hasattr(t, "total_seconds") else t / 1e9 for t in times],
        np.arange(n) / FPS,
        atol=1e-6,
    )
    rope = np.array([s[0] for s in by_frame(rope_rows, "LineStrips3D:strips")])
    np.testing.assert_allclose(rope, pb.particles, atol=1e-6)
    rope_rgb = [int(255 * c) for c in demo.rope_params().colour]
    for r in rope_rows:
        rgba = r["LineStrips3D:colors"][0]
        assert [(rgba >> s) & 255 for s in (24, 16, 8)] == rope_rgb
        assert r["LineStrips3D:radii"] == pytest.approx([demo.rope_params().radius])
    for i, arm in enumerate(("left", "right")):
        rows = rec[f"/world/gripper/{arm}"]
        np.testing.assert_allclose(
            np.array(by_frame(rows, "Transform3D:translation"))[:, 0], pb.gripper_poses[:, i, :3]
        )
        np.testing.assert_allclose(
            np.array(by_frame(rows, "Transform3D:quaternion"))[:, 0],
            pb.gripper_poses[:, i, 3:7],
            atol=1e-6,
        )
        got = by_frame(rec[f"/world/gripper/{arm}/openness"], "Scalars:scalars")
        np.testing.assert_allclose(np.array(got)[:, 0], pb.openness[:, i])
    human = by_frame(rec["/world/chunks/human"], "LineStrips3D:strips")
    assert len(human) == n
    for t in range(n):
        want = human_chunk(poses, t, 20)
        np.testing.assert_allclose(np.array(human[t][0]), want[:, 0:3], atol=1e-6)
        np.testing.assert_allclose(np.array(human[t][1]), want[:, 8:11], atol=1e-6)
    vision = sorted(rec["/world/chunks/vision"], key=lambda r: r["frame"])
    assert [r["frame"] for r in vision] == list(range(series.done))  # computed frames only
    for r in vision:
        c = series.chunk_at(r["frame"])
        np.testing.assert_allclose(np.array(r["LineStrips3D:strips"][1]), c[:, 8:11], atol=1e-6)
        rgba = r["LineStrips3D:colors"]
        assert len(rgba) == 2
        assert [(rgba[0] >> s) & 255 for s in (24, 16, 8)] == list(style.VISION_POLICY)


def test_frames_are_not_logged_one_call_at_a_time(recorded) -> None:
    demo, _, rec, log_calls = recorded
    assert len(rec["/world/rope"]) == len(demo.poses()) == 30
    assert log_calls <= 6, log_calls  # only the static parts (world, cloud, skeleton)
