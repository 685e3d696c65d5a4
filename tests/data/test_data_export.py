"""Exports: each format's keys, dtypes and shapes, read back; revisions; atomic output."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest
from data_helpers import build_dataset, write_perception, write_playback
from typer.testing import CliRunner

from core.data.store import Dataset
from core.data.video import read_mp4, video_info
from core.export import exporter as export_mod
from core.export.exporter import ExportError, export_dataset
from core.sim.derived import read_playback_particles

T, N = 8, 10


@pytest.fixture
def ds(tmp_path: Path) -> Dataset:
    ds = build_dataset(tmp_path / "ds", T=T, n_particles=N)
    # d1 was corrected (revision 1) and its playback rebuilt from it; d2 corrected but stale
    for demo_id in ("d1", "d2"):
        demo = ds.demo(demo_id)
        demo.revisions().append(None, "ana", [{"op": "x"}], np.zeros((3, 3)), [], np.ones((N, 3)))
    write_playback(ds.demo("d1"), T, N, offset=100.0, revision=1)
    ds.demo("d0").set_review("reviewed", by="ana")
    return ds


def _manifest(out: Path) -> dict:
    return json.loads((out / "ropetwin_manifest.json").read_text())


def test_lerobot_v3(ds: Dataset, tmp_path: Path) -> None:
    out = tmp_path / "lr"
    res = export_dataset(ds, out, "lerobot", progress=False)
    assert res.n_episodes == 3 and res.skipped == []
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 30
    assert (
        info["total_episodes"] == 3 and info["total_frames"] == 3 * T and info["total_tasks"] == 1
    )
    assert info["chunks_size"] == 1000
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == (
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    assert info["splits"] == {"train": "0:1", "val": "1:2", "test": "2:3"}
    feats = info["features"]
    assert feats["observation.state"]["shape"] == [16] and feats["action"]["shape"] == [16]
    assert feats["observation.state"]["dtype"] == "float32"
    assert len(feats["observation.state"]["names"]) == 16
    assert feats["observation.particles"] == {
        "dtype": "float32",
        "shape": [N, 3],
        "names": ["particle", "xyz"],
    }
    for cam in ("left", "right"):
        f = feats[f"observation.images.{cam}"]
        assert f["dtype"] == "video" and f["shape"] == [24, 32, 3]
        assert f["names"] == ["height", "width", "channels"] and f["info"]["video.fps"] == 30
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert feats[key]["shape"] == [1]

    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    assert data.num_rows == 3 * T
    assert str(data.schema.field("observation.state").type) == "fixed_size_list<element: float>[16]"
    assert str(data.schema.field("timestamp").type) == "float"
    assert str(data.schema.field("index").type) == "int64"
    df = data.to_pandas()
    state = np.stack(df["observation.state"].to_numpy())
    action = np.stack(df["action"].to_numpy())
    parts = np.array([np.stack(p) for p in df["observation.particles"]])
    assert state.shape == (3 * T, 16) and parts.shape == (3 * T, N, 3)
    np.testing.assert_array_equal(df["index"], np.arange(3 * T))
    np.testing.assert_array_equal(df["episode_index"], np.repeat([0, 1, 2], T))
    np.testing.assert_array_equal(df["frame_index"], np.tile(np.arange(T), 3))
    np.testing.assert_allclose(df["timestamp"][:T], np.arange(T) / 30, atol=1e-6)
    poses1 = ds.demo("d1").poses()
    np.testing.assert_allclose(state[T : 2 * T], poses1, atol=1e-6)
    np.testing.assert_allclose(action[T : 2 * T - 1], poses1[1:], atol=1e-6)
    np.testing.assert_allclose(parts[T : 2 * T], read_playback_particles(ds.demo("d1")), atol=1e-6)

    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pandas()
    assert list(eps["episode_index"]) == [0, 1, 2] and list(eps["length"]) == [T] * 3
    assert list(eps["dataset_from_index"]) == [0, T, 2 * T]
    assert list(eps["dataset_to_index"]) == [T, 2 * T, 3 * T]
    assert list(eps["tasks"][0]) == ["untangle the rope"]
    for col in ("data/chunk_index", "data/file_index", "meta/episodes/chunk_index"):
        assert list(eps[col]) == [0, 0, 0]
    key = "videos/observation.images.left"
    np.testing.assert_allclose(eps[f"{key}/from_timestamp"], [0, T / 30, 2 * T / 30])
    np.testing.assert_allclose(eps[f"{key}/to_timestamp"], [T / 30, 2 * T / 30, 3 * T / 30])
    assert len(eps["stats/observation.state/mean"][0]) == 16

    tasks = pq.read_table(out / "meta" / "tasks.parquet").to_pandas()
    assert list(tasks.index) == ["untangle the rope"] and list(tasks["task_index"]) == [0]

    stats = json.loads((out / "meta" / "stats.json").read_text())
    for k in ("min", "max", "mean", "std", "count"):
        assert k in stats["observation.state"]
    assert np.array(stats["observation.state"]["mean"]).shape == (16,)
    assert np.array(stats["observation.particles"]["max"]).shape == (N, 3)
    assert np.array(stats["observation.images.left"]["mean"]).shape == (3, 1, 1)
    assert stats["action"]["count"] == [3 * T]
    np.testing.assert_allclose(stats["observation.state"]["mean"], state.mean(0), atol=1e-5)

    env = np.stack(df["observation.environment_state"].to_numpy())
    np.testing.assert_array_equal(env, parts.reshape(3 * T, 3 * N))
    assert feats["observation.environment_state"]["shape"] == [3 * N]
    for q in ("q01", "q10", "q50", "q90", "q99"):
        per_episode = np.quantile(state.reshape(3, T, 16), float(q[1:]) / 100, axis=1)
        np.testing.assert_allclose(  # as LeRobot 0.4.4: the frame-weighted mean over episodes
            stats["observation.state"][q], per_episode.mean(0), atol=1e-6
        )
        np.testing.assert_allclose(
            eps[f"stats/action/{q}"][1],
            np.quantile(action[T : 2 * T], float(q[1:]) / 100, axis=0),
            atol=1e-6,
        )
        assert np.array(stats["observation.images.left"][q]).shape == (3, 1, 1)
        assert np.array(stats["observation.environment_state"][q]).shape == (3 * N,)
    assert stats["observation.images.left"]["count"] == [3 * T]  # frames, not pixels
    assert feats["observation.images.left"]["info"]["video.codec"] == "h264"

    vid = out / "videos" / "observation.images.left" / "chunk-000" / "file-000.mp4"
    assert tuple(video_info(vid)) == (3 * T, 24, 32, 30.0, "h264")
    frames = read_mp4(vid)
    src = ds.demo("d1").wrist_frames("left")
    assert np.abs(frames[T : 2 * T].astype(int) - src.astype(int)).mean() < 3


def test_manifest_records_revisions_and_stale_playback(ds: Dataset, tmp_path: Path) -> None:
    export_dataset(ds, tmp_path / "n", "npz", progress=False)
    eps = {e["id"]: e for e in _manifest(tmp_path / "n")["episodes"]}
    assert eps["d0"]["revision"] is None and eps["d0"]["warnings"] == []
    assert eps["d1"]["revision"] == 1 and eps["d1"]["playback_revision"] == 1
    assert eps["d1"]["warnings"] == []
    assert eps["d2"]["revision"] == 1 and eps["d2"]["playback_revision"] is None
    assert "latest is 1" in eps["d2"]["warnings"][0]
    assert _manifest(tmp_path / "n")["code_version"].startswith("ropetwin")


def test_act_hdf5(ds: Dataset, tmp_path: Path) -> None:
    out = tmp_path / "act"
    export_dataset(ds, out, "act-hdf5", progress=False)
    files = sorted(p.name for p in out.glob("*.hdf5"))
    assert files == ["episode_0.hdf5", "episode_1.hdf5", "episode_2.hdf5"]
    with h5py.File(out / "episode_1.hdf5", "r") as f:
        assert bool(f.attrs["sim"]) is False
        assert f.attrs["demo_id"] == "d1" and int(f.attrs["revision"]) == 1
        assert f["/observations/qpos"].shape == (T, 16)
        assert f["/observations/qpos"].dtype == np.float32
        assert f["/observations/qvel"].shape == (T, 16)
        assert f["/action"].shape == (T, 16) and f["/action"].dtype == np.float32
        assert f["/observations/particles"].shape == (T, N, 3)
        for cam in ("left", "right"):
            img = f[f"/observations/images/{cam}"]
            assert img.shape == (T, 24, 32, 3) and img.dtype == np.uint8
        poses = ds.demo("d1").poses()
        np.testing.assert_allclose(f["/observations/qpos"][()], poses, atol=1e-6)
        np.testing.assert_allclose(f["/action"][:-1], poses[1:], atol=1e-6)
        np.testing.assert_allclose(
            f["/observations/particles"][()], read_playback_particles(ds.demo("d1"))
        )


def _analytic_velocity(T: int, seed: int, fps: float) -> np.ndarray:
    """d/dt of data_helpers.make_poses (T frames at `fps`), worked out by hand: positions and
    openness are linear or a sine in s = frame / (T - 1); each quaternion is a rotation about z
    by theta = 0.5 s + arm, q = (0, 0, sin(theta/2), cos(theta/2))."""
    s = np.linspace(0.0, 1.0, T)
    ds_dt = fps / (T - 1)
    vel = np.zeros((T, 16))
    for arm in (0, 1):
        b = arm * 8
        theta = 0.5 * s + arm
        vel[:, b + 0] = 0.05
        vel[:, b + 1] = 0.1 * 2.0 * np.cos(2 * s + seed)
        vel[:, b + 2] = 0.02
        vel[:, b + 5] = 0.25 * np.cos(theta / 2)
        vel[:, b + 6] = -0.25 * np.sin(theta / 2)
        vel[:, b + 7] = -0.5
    return vel * ds_dt


def test_act_hdf5_qvel_is_the_time_derivative_of_qpos(tmp_path: Path) -> None:
    """qvel against the analytic derivative of the test poses, in units per second. 60 frames:
    np.gradient's central differences are then within 0.02 % of the derivative's scale inside
    and its one-sided ends within 2 %; a time base off by the frame rate is 30x off."""
    T60 = 60
    ds = build_dataset(tmp_path / "ds", demos=(("d0", "train"), ("d1", "val")), T=T60, wrist=False)
    out = tmp_path / "act"
    export_dataset(ds, out, "act-hdf5", progress=False)
    for i, seed in ((0, 0), (1, 1)):
        with h5py.File(out / f"episode_{i}.hdf5", "r") as f:
            qvel = f["/observations/qvel"][()].astype(np.float64)
            t = f["/t"][()]
        np.testing.assert_allclose(t, np.arange(T60) / 30.0, atol=1e-12)
        want = _analytic_velocity(T60, seed, 30.0)
        scale = np.abs(want).max(axis=0) + 1e-9  # per channel
        err = np.abs(qvel - want) / scale
        assert err[1:-1].max() < 2e-3, f"inner frames off by {100 * err[1:-1].max():.2f} %"
        assert err[[0, -1]].max() < 0.03, f"end frames off by {100 * err[[0, -1]].max():.2f} %"
        for c in (3, 4, 11, 12):  # qx, qy of both arms never move
            assert np.abs(qvel[:, c]).max() < 1e-6


def _arrow_dtype(feature: dict) -> str:
    return {"float32": "float", "float64": "double", "int64": "int64"}[feature["dtype"]]


def _read_lerobot_v3(root: Path) -> tuple[dict, dict[int, dict[str, np.ndarray]]]:
    """(info, {episode_index: {feature: (T, *shape) array}}) read as the LeRobot v3.0 format
    defines it, not through core.data: meta/info.json gives fps, features and the data/video
    path templates; each row of meta/episodes/chunk-*/file-*.parquet names the data file and
    row range (dataset_from_index..to) and each video's file and time span of the episode."""
    import cv2

    info = json.loads((root / "meta" / "info.json").read_text())
    fps = info["fps"]
    ep_files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    rows = [r for f in ep_files for r in pq.read_table(f).to_pylist()]
    episodes: dict[int, dict[str, np.ndarray]] = {}
    decoded: dict[Path, np.ndarray] = {}
    for row in rows:
        data_file = root / info["data_path"].format(
            chunk_index=row["data/chunk_index"], file_index=row["data/file_index"]
        )
        table = pq.read_table(data_file)
        index = np.asarray(table.column("index").to_pylist())
        sel = np.flatnonzero(
            (index >= row["dataset_from_index"]) & (index < row["dataset_to_index"])
        )
        assert len(sel) == row["length"] == row["dataset_to_index"] - row["dataset_from_index"]
        ep: dict[str, np.ndarray] = {}
        for key, feat in info["features"].items():
            if feat["dtype"] == "video":
                vkey = f"videos/{key}"
                path = root / info["video_path"].format(
                    video_key=key,
                    chunk_index=row[f"{vkey}/chunk_index"],
                    file_index=row[f"{vkey}/file_index"],
                )
                if path not in decoded:
                    cap, frames = cv2.VideoCapture(str(path)), []
                    while (got := cap.read())[0]:
                        frames.append(cv2.cvtColor(got[1], cv2.COLOR_BGR2RGB))
                    cap.release()
                    decoded[path] = np.stack(frames)
                first = round(row[f"{vkey}/from_timestamp"] * fps)
                last = round(row[f"{vkey}/to_timestamp"] * fps)
                ep[key] = decoded[path][first:last]
                assert ep[key].shape == (row["length"], *feat["shape"]), key
                continue
            field = table.schema.field(key).type
            while hasattr(field, "value_type"):
                field = field.value_type
            assert str(field) == _arrow_dtype(feat), (key, field)
            col = table.column(key).take(sel).to_pylist()
            ep[key] = np.asarray(col, dtype=feat["dtype"]).reshape(len(sel), *feat["shape"])
        assert (ep["episode_index"][:, 0] == row["episode_index"]).all()
        episodes[row["episode_index"]] = ep
    return info, episodes


def test_lerobot_v3_read_back_by_the_format_spec(ds: Dataset, tmp_path: Path) -> None:
    """Every episode, read by the format's own rules (above), is its demo: state = poses[t],
    action = poses[t+1] (the last frame repeated), the playback particles, frame index and
    timestamps at the dataset's fps, the wrist videos frame for frame; stats.json agrees
    with the frames; tasks resolve through tasks.parquet."""
    out = tmp_path / "lr"
    export_dataset(ds, out, "lerobot", progress=False)
    info, episodes = _read_lerobot_v3(out)
    manifest = {e["episode_index"]: e["id"] for e in _manifest(out)["episodes"]}
    assert sorted(episodes) == sorted(manifest) == list(range(info["total_episodes"]))
    fps = info["fps"]
    for i, ep in episodes.items():
        demo = ds.demo(manifest[i])
        poses = demo.poses()
        n = len(poses)
        np.testing.assert_array_equal(ep["frame_index"][:, 0], np.arange(n))
        np.testing.assert_allclose(ep["timestamp"][:, 0], np.arange(n) / fps, atol=1e-6)
        np.testing.assert_allclose(ep["observation.state"], poses, atol=1e-6)
        np.testing.assert_allclose(
            ep["action"], poses[np.minimum(np.arange(n) + 1, n - 1)], atol=1e-6
        )
        np.testing.assert_allclose(
            ep["observation.particles"], read_playback_particles(demo), atol=1e-6
        )
        for cam in ("left", "right"):
            src = demo.wrist_frames(cam).astype(int)
            diff = np.abs(ep[f"observation.images.{cam}"].astype(int) - src).mean()
            assert diff < 8, (i, cam, diff)  # lossy MPEG-4 of smooth gradients
    every = {
        k: np.concatenate([ep[k] for ep in episodes.values()])
        for k in ("observation.state", "action")
    }
    stats = json.loads((out / "meta" / "stats.json").read_text())
    for key, arr in every.items():
        st = stats[key]
        np.testing.assert_allclose(st["mean"], arr.mean(0), atol=1e-5)
        np.testing.assert_allclose(st["std"], arr.std(0), atol=1e-5)
        np.testing.assert_allclose(st["min"], arr.min(0), atol=1e-6)
        np.testing.assert_allclose(st["max"], arr.max(0), atol=1e-6)
        assert st["count"] == [len(arr)]
    tasks = pq.read_table(out / "meta" / "tasks.parquet").to_pandas()
    names = {int(ti): name for name, ti in zip(tasks.index, tasks["task_index"], strict=True)}
    for ep in episodes.values():
        assert {names[int(ti)] for ti in ep["task_index"][:, 0]} == {"untangle the rope"}


def test_npz(ds: Dataset, tmp_path: Path) -> None:
    out = tmp_path / "n"
    export_dataset(ds, out, "npz", progress=False)
    with np.load(out / "episodes" / "d0.npz") as z:
        assert set(z.files) == {"t", "state", "action", "particles", "wrist_left", "wrist_right"}
        assert z["state"].shape == (T, 16) and z["state"].dtype == np.float32
        assert z["particles"].shape == (T, N, 3)
        assert z["wrist_left"].shape == (T, 24, 32, 3) and z["wrist_left"].dtype == np.uint8
        np.testing.assert_allclose(z["t"], np.arange(T) / 30)


def test_filters_and_missing_playback(ds: Dataset, tmp_path: Path) -> None:
    res = export_dataset(ds, tmp_path / "a", "npz", splits=["val", "test"], progress=False)
    assert [e["id"] for e in res.episodes] == ["d1", "d2"]
    res = export_dataset(ds, tmp_path / "b", "npz", reviewed_only=True, progress=False)
    assert [e["id"] for e in res.episodes] == ["d0"]
    assert {s["id"] for s in res.skipped} == {"d1", "d2"}
    (ds.demo("d0").derived_dir / "playback.npz").unlink()
    res = export_dataset(ds, tmp_path / "c", "npz", progress=False)
    assert [s["id"] for s in res.skipped] == ["d0"] and "playback" in res.skipped[0]["reason"]
    res = export_dataset(ds, tmp_path / "d", "npz", missing_playback="static", progress=False)
    assert "no initial particles" in res.skipped[0]["reason"]  # no revision, no perception
    write_perception(ds.demo("d0"), np.full((N, 3), 0.5))
    res = export_dataset(ds, tmp_path / "d2", "npz", missing_playback="static", progress=False)
    e0 = next(e for e in res.episodes if e["id"] == "d0")
    assert e0["particles_source"] == "static-initial-state"
    with np.load(tmp_path / "d2" / "episodes" / "d0.npz") as z:
        np.testing.assert_allclose(z["particles"], np.full((T, N, 3), 0.5))
    with pytest.raises(ExportError, match="nothing to export"):
        export_dataset(ds, tmp_path / "e", "npz", splits=["nope"], progress=False)
    assert not (tmp_path / "e").exists()


def test_killed_export_leaves_nothing(ds: Dataset, tmp_path: Path, monkeypatch) -> None:
    real = export_mod.load_episode
    calls = []

    def dies_on_second(demo, missing):
        calls.append(demo.id)
        if len(calls) == 2:
            raise KeyboardInterrupt  # as if the process were interrupted mid-export
        return real(demo, missing)

    monkeypatch.setattr(export_mod, "load_episode", dies_on_second)
    for fmt in ("lerobot", "act-hdf5"):
        calls.clear()
        with pytest.raises(KeyboardInterrupt):
            export_dataset(ds, tmp_path / "out", fmt, progress=False)
        assert list(tmp_path.glob("*out*")) == []  # no OUT, no hidden temp folder
    monkeypatch.setattr(export_mod, "load_episode", real)
    export_dataset(ds, tmp_path / "out", "npz", progress=False)
    with pytest.raises(ExportError, match="already exists"):
        export_dataset(ds, tmp_path / "out", "npz", progress=False)
    for target in (ds.path, tmp_path):  # never replace the dataset or a folder holding it
        with pytest.raises(ExportError, match="refusing"):
            export_dataset(ds, target, "npz", progress=False, overwrite=True)
    assert (ds.path / "dataset.json").exists()
    export_dataset(ds, tmp_path / "out", "act-hdf5", progress=False, overwrite=True)
    assert _manifest(tmp_path / "out")["format"] == "act-hdf5"
    assert not (tmp_path / "out" / "episodes").exists()


def test_cli_export(ds: Dataset, tmp_path: Path) -> None:
    from app.cli import app

    out = tmp_path / "cli"
    r = CliRunner().invoke(
        app, ["export", "--format", "lerobot", str(ds.path), str(out), "--split", "train"]
    )
    assert r.exit_code == 0, r.output
    assert json.loads((out / "meta" / "info.json").read_text())["total_episodes"] == 1
    r = CliRunner().invoke(app, ["export", "--format", "zip", str(ds.path), str(tmp_path / "z")])
    assert r.exit_code == 1 and "unknown export format" in r.output


def test_overwrite_without_the_atomic_swap(ds: Dataset, tmp_path: Path, monkeypatch) -> None:
    """Where the system cannot swap folders atomically, the two-rename fallback replaces the
    export, and a kill between its renames is undone by the next export."""
    exports = tmp_path / "exports"
    out = exports / "out"
    export_dataset(ds, out, "npz", progress=False)
    import core.data.atomic as atomic_mod

    monkeypatch.setattr(atomic_mod, "exchange_paths", lambda a, b: False)
    export_dataset(ds, out, "act-hdf5", progress=False, overwrite=True)
    assert _manifest(out)["format"] == "act-hdf5"
    assert [p.name for p in exports.iterdir()] == ["out"]  # nothing set aside or left over

    real_rename = export_mod.os.rename
    renames = []

    def dies_after_setting_aside(src, dst):
        real_rename(src, dst)
        renames.append(dst)
        if ".old-" in str(dst):
            raise KeyboardInterrupt  # killed between the two renames

    monkeypatch.setattr(export_mod.os, "rename", dies_after_setting_aside)
    with pytest.raises(KeyboardInterrupt):
        export_dataset(ds, out, "npz", progress=False, overwrite=True)
    monkeypatch.setattr(export_mod.os, "rename", real_rename)
    assert not out.exists() and list(exports.glob(".out.old-*"))
    with pytest.raises(ExportError, match="restored the previous export"):
        export_dataset(ds, out, "npz", progress=False)  # no --overwrite: restored, kept
    assert _manifest(out)["format"] == "act-hdf5"
    assert not list(exports.glob(".out.old-*"))


def test_act_hdf5_fixed_episode_length_stacks(tmp_path: Path) -> None:
    """Stock ACT's get_norm_stats stacks every episode's qpos/action: unequal lengths fail, a
    fixed --episode-length (last frame held, true length kept) stacks."""
    from data_helpers import make_poses, smooth_frames

    ds = build_dataset(tmp_path / "ds", demos=(("d0", "train"),), T=T, n_particles=N)
    long = ds.add_demo(
        "d1",
        "rope_a",
        "train",
        "synthetic",
        make_poses(T + 5, seed=1),
        wrist={c: smooth_frames(T + 5, seed=7) for c in ("left", "right")},
    )
    write_playback(long, T + 5, N)

    def stack(out: Path, key: str) -> np.ndarray:
        arrays = []
        for i in range(2):
            with h5py.File(out / f"episode_{i}.hdf5", "r") as f:
                arrays.append(f[key][()])
        return np.stack(arrays)

    export_dataset(ds, tmp_path / "plain", "act-hdf5", progress=False)
    with pytest.raises(ValueError, match="same shape"):
        stack(tmp_path / "plain", "/observations/qpos")

    out = tmp_path / "fixed"
    export_dataset(ds, out, "act-hdf5", progress=False, episode_length="max")
    qpos, action = stack(out, "/observations/qpos"), stack(out, "/action")
    assert qpos.shape == action.shape == (2, T + 5, 16)
    with h5py.File(out / "episode_0.hdf5", "r") as f:
        assert int(f.attrs["true_length"]) == T
        poses = ds.demo("d0").poses()
        np.testing.assert_allclose(f["/observations/qpos"][:T], poses, atol=1e-6)
        np.testing.assert_allclose(
            f["/observations/qpos"][T:], np.repeat(poses[-1:], 5, 0), atol=1e-6
        )
        np.testing.assert_allclose(f["/action"][T:], np.repeat(poses[-1:], 5, 0), atol=1e-6)
        assert not f["/observations/qvel"][T:].any()
        img = f["/observations/images/left"][()]
        assert img.shape[0] == T + 5 and (img[T:] == img[T - 1]).all()
        assert f["/observations/particles"].shape == (T + 5, N, 3)
        np.testing.assert_allclose(np.diff(f["/t"][()]), 1 / 30)
    with h5py.File(out / "episode_1.hdf5", "r") as f:
        assert int(f.attrs["true_length"]) == T + 5
    assert _manifest(out)["episode_length"] == T + 5

    export_dataset(ds, tmp_path / "cut", "act-hdf5", progress=False, episode_length=T)
    assert stack(tmp_path / "cut", "/action").shape == (2, T, 16)
    eps = _manifest(tmp_path / "cut")["episodes"]
    assert eps[1]["true_length"] == T and "cut from" in eps[1]["warnings"][0]
    with pytest.raises(ValueError, match="act-hdf5 format only"):
        export_dataset(ds, tmp_path / "x", "npz", progress=False, episode_length=10)
    with pytest.raises(ValueError, match="positive integer"):
        export_dataset(ds, tmp_path / "x", "act-hdf5", progress=False, episode_length="-3")


def test_image_stats_from_histograms_equal_numpy() -> None:
    """LeRobot's per-channel image stats, computed exactly from 256-bin histograms."""
    from core.export.lerobot import image_stats, sample_frames

    frames = np.random.default_rng(5).integers(0, 256, (150, 20, 30, 3), dtype=np.uint8)
    frames[..., 2] //= 9  # a skewed channel
    sub = sample_frames(frames)
    assert len(sub) == 100  # LeRobot samples 100 of 150 frames
    got = image_stats(sub)
    px = sub.reshape(-1, 3) / 255.0
    want = {"min": px.min(0), "max": px.max(0), "mean": px.mean(0), "std": px.std(0)}
    for q in (1, 10, 50, 90, 99):
        want[f"q{q:02d}"] = np.quantile(px, q / 100, axis=0)
    for k, v in want.items():
        np.testing.assert_allclose(got[k], v, atol=1e-12, err_msg=k)
    assert got["count"].tolist() == [100]
