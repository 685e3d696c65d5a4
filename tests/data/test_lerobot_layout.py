"""An independent reader of our LeRobot export, by the v3.0 layout (info.json templates, the
episodes table, multi-episode parquet and mp4 files, stats.json as LeRobot 0.4 validates it),
with pyarrow and PyAV only: nothing from core.export is used to read it back."""

from __future__ import annotations

import json
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from data_helpers import build_dataset

from core.export.exporter import export_dataset

T, N = 12, 10
STAT_KEYS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
ARROW = {"float32": pa.float32(), "int64": pa.int64()}


@pytest.fixture(scope="module")
def export(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("layout")
    ds = build_dataset(root / "ds", T=T, n_particles=N)
    export_dataset(ds, root / "lr", "lerobot", progress=False)
    return root / "ds", root / "lr"


def _column_shape(col: pa.ChunkedArray) -> tuple[pa.DataType, list[int]]:
    """The scalar type and per-row shape of a parquet column (nested lists unrolled)."""
    typ, shape, first = col.type, [], col.combine_chunks()
    while pa.types.is_list(typ) or pa.types.is_fixed_size_list(typ):
        item = first[0]
        shape.append(len(item))
        first = item.values
        typ = typ.value_type
    return typ, shape or [1]


def test_info_features_match_the_data_files(export) -> None:
    _, out = export
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0"
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pandas()
    assert len(eps) == info["total_episodes"] and eps["length"].sum() == info["total_frames"]
    for split, rng in info["splits"].items():
        a, b = map(int, rng.split(":"))
        assert 0 <= a < b <= info["total_episodes"], split
    files = {(r["data/chunk_index"], r["data/file_index"]) for _, r in eps.iterrows()}
    for chunk, file in files:
        table = pq.read_table(out / info["data_path"].format(chunk_index=chunk, file_index=file))
        for name, feat in info["features"].items():
            if feat["dtype"] == "video":
                assert name not in table.column_names
                continue
            typ, shape = _column_shape(table[name])
            assert typ == ARROW[feat["dtype"]] and shape == feat["shape"], name
        rows = table.to_pandas()
        for _, ep in eps.iterrows():  # each episode's rows: its global index range, in order
            mine = rows[rows["episode_index"] == ep["episode_index"]]
            assert list(mine["index"]) == list(
                range(ep["dataset_from_index"], ep["dataset_to_index"])
            )
            assert list(mine["frame_index"]) == list(range(ep["length"]))
    env = np.stack(rows["observation.environment_state"].to_numpy())
    parts = np.array([np.stack(p) for p in rows["observation.particles"]])
    np.testing.assert_array_equal(env, parts.reshape(len(rows), -1))


def test_stats_json_as_lerobot_validates_it(export) -> None:
    _, out = export
    info = json.loads((out / "meta" / "info.json").read_text())
    stats = json.loads((out / "meta" / "stats.json").read_text())
    for name, feat in info["features"].items():
        s = {k: np.asarray(v) for k, v in stats[name].items()}
        assert set(s) == STAT_KEYS, name
        assert s["count"].shape == (1,)
        want = (3, 1, 1) if feat["dtype"] == "video" else tuple(feat["shape"])
        for k in STAT_KEYS - {"count"}:
            assert s[k].shape == want, (name, k)
        assert np.all(s["min"] <= s["q01"] + 1e-12) and np.all(s["q01"] <= s["q50"] + 1e-12)
        assert np.all(s["q50"] <= s["q99"] + 1e-12) and np.all(s["q99"] <= s["max"] + 1e-12)
        if feat["dtype"] == "video":
            assert s["count"][0] == info["total_frames"]  # frames (all of them below 100)
            assert 0.0 <= s["min"].min() and s["max"].max() <= 1.0
        else:
            assert s["count"][0] == info["total_frames"]


def _packets(container) -> list[tuple[float, bytes]]:
    s = container.streams.video[0]
    return [(float(p.pts * p.time_base), bytes(p)) for p in container.demux(s) if p.size]


def test_each_episode_video_is_the_stored_stream(export) -> None:
    """The episode's span of the concatenated mp4 holds exactly the demo's stored packets (a
    stream copy: nothing re-encoded), at [from_timestamp, to_timestamp)."""
    ds_root, out = export
    info = json.loads((out / "meta" / "info.json").read_text())
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pandas()
    demo_ids = [
        e["id"] for e in json.loads((out / "ropetwin_manifest.json").read_text())["episodes"]
    ]
    for cam in ("left", "right"):
        key = f"observation.images.{cam}"
        assert info["features"][key]["info"]["video.codec"] == "h264"
        for _, ep in eps.iterrows():
            path = out / info["video_path"].format(
                video_key=key,
                chunk_index=ep[f"videos/{key}/chunk_index"],
                file_index=ep[f"videos/{key}/file_index"],
            )
            a, b = ep[f"videos/{key}/from_timestamp"], ep[f"videos/{key}/to_timestamp"]
            with av.open(str(path)) as c:
                assert c.streams.video[0].codec_context.name == "h264"
                span = [data for t, data in _packets(c) if a - 1e-4 <= t < b - 1e-4]
            src = ds_root / "demos" / demo_ids[ep["episode_index"]] / "wrist" / f"{cam}.mp4"
            with av.open(str(src)) as c:
                stored = [data for _, data in _packets(c)]
            assert len(span) == ep["length"] and span == stored
