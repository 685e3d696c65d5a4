"""Wrist streams: H.264 written once, read from a file or from bytes alike, older mp4v streams
still read and exported as H.264, bad input named."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from data_helpers import build_dataset, smooth_frames

from core.data.errors import DemoFormatError
from core.data.video import Mp4Concat, encode_mp4, read_mp4, video_info, write_mp4
from core.export.exporter import export_dataset


def _write_mp4v(path: Path, frames: np.ndarray) -> None:
    """A stream as datasets before H.264 stored them (OpenCV's MPEG-4 Part 2)."""
    import cv2

    h, w = frames.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (w, h))
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()


def test_h264_round_trip_from_file_and_bytes(tmp_path: Path) -> None:
    frames = smooth_frames(20, 48, 64)
    path = write_mp4(tmp_path / "v.mp4", frames)
    assert tuple(video_info(path)) == (20, 48, 64, 30.0, "h264")
    from_file, from_bytes = read_mp4(path), read_mp4(path.read_bytes())
    np.testing.assert_array_equal(from_file, from_bytes)
    assert np.abs(from_file.astype(int) - frames).mean() < 2.5  # crf 18 on gradients


def test_concatenation_keeps_timestamps(tmp_path: Path) -> None:
    # Each part is encoded once: x264 need not give the same bytes twice on every machine (CI
    # once decoded a second encode 9 levels off on 3 % of one frame's pixels).
    a, b = encode_mp4(smooth_frames(10, seed=1)), encode_mp4(smooth_frames(7, seed=9))
    cat = Mp4Concat(tmp_path / "cat.mp4")
    assert cat.add(a) == (0.0, 10)
    assert cat.add(b) == (10 / 30, 7)
    cat.close()
    both = read_mp4(tmp_path / "cat.mp4")
    np.testing.assert_array_equal(both[:10], read_mp4(a))
    np.testing.assert_array_equal(both[10:], read_mp4(b))
    assert not cat.accepts(encode_mp4(smooth_frames(3, 48, 64)))  # another size


def test_bad_video_input_is_named(tmp_path: Path) -> None:
    with pytest.raises(DemoFormatError, match="even width/height"):
        write_mp4(tmp_path / "odd.mp4", np.zeros((2, 25, 32, 3), np.uint8))
    assert not (tmp_path / "odd.mp4").exists()
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video at all")
    with pytest.raises(DemoFormatError, match="bad.mp4.*cannot be opened"):
        read_mp4(bad)
    with pytest.raises(DemoFormatError, match="missing file"):
        video_info(tmp_path / "none.mp4")


def test_older_mp4v_datasets_still_read_and_export_h264(tmp_path: Path) -> None:
    ds = build_dataset(tmp_path / "ds", demos=(("d0", "train"),), T=8)
    demo = ds.demo("d0")
    frames = smooth_frames(8, seed=3)
    _write_mp4v(demo.wrist_path("left"), frames)
    assert video_info(demo.wrist_path("left")).codec == "mpeg4"
    assert np.abs(demo.wrist_frames("left").astype(int) - frames).mean() < 8
    out = tmp_path / "lr"
    export_dataset(ds, out, "lerobot", progress=False)
    info = json.loads((out / "meta" / "info.json").read_text())
    vid = out / "videos" / "observation.images.left" / "chunk-000" / "file-000.mp4"
    assert info["features"]["observation.images.left"]["info"]["video.codec"] == "h264"
    assert tuple(video_info(vid))[:1] + tuple(video_info(vid))[4:] == (8, "h264")
