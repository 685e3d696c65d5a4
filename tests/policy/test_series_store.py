"""Chunk series stored with their run (core.policy.series_store) and computed from the viewed
frame outwards (core.policy.series), on real tiny runs trained from a core.data store."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from policy_demos import make_demo
from typer.testing import CliRunner

from app.cli import app
from core.data.store import Dataset
from core.policy import series as S
from core.policy.dataset import all_chunk_indices, chunk_indices, load_demo_arrays, load_npz
from core.policy.run import load_run, predict_chunks
from core.policy.series_store import SeriesStore, store_run_series, weights_key
from core.sim.playback import PlaybackResult

ROPE = {"length": 0.4, "radius": 0.005, "name": "rope_a"}
IDS = ["demo0", "demo1", "demo2", "demo3"]


def _frames(n: int, seed: int) -> np.ndarray:
    y, x = np.mgrid[0:32, 0:32]
    f = np.stack([(x * 8 + 4 * t + seed * 30) % 256 for t in range(n)]).astype(np.uint8)
    return np.stack([f, np.broadcast_to(y * 8, f.shape), 255 - f], axis=-1).astype(np.uint8)


def _save_playback(demo, particles: np.ndarray, revision=None) -> None:
    n = len(particles)
    PlaybackResult(
        particles=particles.astype(np.float32),
        gripper_poses=np.zeros((n, 2, 7), np.float32),
        openness=np.ones((n, 2), np.float32),
        grasped=np.zeros((n, 2), bool),
    ).save(demo.derived_dir / "playback.npz")
    demo.record_provenance("playback", revision=revision)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A 4-demo store (26 frames, 32x32 wrist MP4s and depth) with a tiny particle, vision and
    rgbd run,
    each trained 2 steps by `train_from_source` (which stores their series)."""
    from core.policy.train import TrainOptions, build_config, train_from_source

    root = tmp_path_factory.mktemp("series") / "ds"
    ds = Dataset.create(root, ropes={"rope_a": ROPE})
    for i, (demo_id, split) in enumerate(zip(IDS, ["train", "train", "val", "test"], strict=True)):
        d = make_demo(demo_id, split, 26, i)
        fr = _frames(26, i)
        demo = ds.add_demo(
            demo_id,
            "rope_a",
            split,
            "synthetic",
            d.poses.astype(np.float64),
            wrist={"left": fr, "right": fr[:, ::-1].copy()},
            wrist_depth={"left": _depth(26, i), "right": _depth(26, i + 7)},
        )
        _save_playback(demo, d.particles)
    opts = TrainOptions(steps=2, device="cpu", eval_every=2, progress=False)
    for variant, size in (("particles", None), ("vision", "32x32"), ("rgbd", "32x32")):
        cfg = build_config(variant, tiny=True, image_size=size, backbone_weights=None)
        train_from_source(root, cfg, root / "runs" / variant, opts)
    return root


@pytest.fixture
def ds(trained, tmp_path):
    out = tmp_path / "ds"
    shutil.copytree(trained, out)
    return out


def _depth(n: int, seed: int) -> np.ndarray:
    """(n, 32, 32) uint16 wrist depth in mm, different per frame (the rgbd run reads it)."""
    rng = np.random.default_rng(100 + seed)
    return rng.integers(200, 900, size=(n, 32, 32)).astype(np.uint16)


def _stamps(store: SeriesStore) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in sorted(store.dir.glob("*.npz"))}


@pytest.mark.parametrize("variant", ["particles", "vision", "rgbd"])
def test_training_stores_every_demos_series_equal_to_the_policys_chunks(trained, variant):
    run_dir = trained / "runs" / variant
    store = SeriesStore(run_dir)
    index = store.index()
    assert sorted(index["demos"]) == IDS  # every split, not only train/val
    run = load_run(run_dir)
    demo = Dataset.open(trained).demo("demo2")
    inputs = S.inputs_from_demo(run.config, demo)
    entry = index["demos"]["demo2"]
    assert entry["weights_key"] == weights_key(run_dir) and entry["inputs_key"] == inputs.key
    got = store.load("demo2", inputs.key)
    assert got is not None and got.origin == "stored" and got.complete
    want = predict_chunks(run, demo, range(26), batch_size=1)
    np.testing.assert_allclose(got.chunks, want, atol=1e-5)
    np.testing.assert_allclose(got.l1_end, S.l1_end_series(want, demo.poses()), atol=1e-6)


def test_stored_series_are_used_not_recomputed(ds):
    """A second `store_run_series` (what `ropetwin eval` or `series` runs) keeps every file."""
    run_dir = ds / "runs" / "particles"
    store = SeriesStore(run_dir)
    before = _stamps(store)
    rep = store_run_series(run_dir, ds, progress=False)
    assert rep.computed == [] and rep.kept == IDS and rep.skipped == {}
    assert _stamps(store) == before


def test_a_retrained_run_invalidates_all_its_series(ds):
    from safetensors.numpy import load_file, save_file

    run_dir = ds / "runs" / "particles"
    store = SeriesStore(run_dir)
    old_key = weights_key(run_dir)
    weights = load_file(run_dir / "model.safetensors")
    name = next(k for k, v in weights.items() if v.dtype == np.float32 and "action_head" in k)
    weights[name] = weights[name] + 0.01
    save_file(weights, run_dir / "model.safetensors")  # "retrained": new content
    assert weights_key(run_dir) != old_key
    run = load_run(run_dir)
    demo = Dataset.open(ds).demo("demo0")
    assert store.load("demo0", S.inputs_from_demo(run.config, demo).key) is None
    rep = store_run_series(run_dir, ds, progress=False)
    assert rep.computed == IDS
    assert {e["weights_key"] for e in store.index()["demos"].values()} == {weights_key(run_dir)}


def test_a_copied_run_folder_keeps_its_series(ds, tmp_path):
    """Keys are content hashes: a run copied back from the GPU machine (new mtimes) is valid."""
    copy = tmp_path / "copied"
    shutil.copytree(ds / "runs" / "vision", copy)
    (copy / "model.safetensors").touch()  # a new mtime, the same weights
    rep = store_run_series(copy, ds, progress=False)
    assert rep.computed == [] and rep.kept == IDS


def test_a_new_playback_invalidates_exactly_that_demos_particle_series(ds):
    """A new revision's playback moves the rope of demo1: its particle series is stale, the
    other demos' are not, and no vision series is (the wrist videos did not change)."""
    from core.policy.configuration_act import ACTConfig

    demo = Dataset.open(ds).demo("demo1")
    pb = PlaybackResult.load(demo.derived_dir / "playback.npz")
    _save_playback(demo, pb.particles + np.float32(0.002), revision=1)
    part, vis = SeriesStore(ds / "runs" / "particles"), SeriesStore(ds / "runs" / "vision")
    before = {"particles": _stamps(part), "vision": _stamps(vis)}
    for store in (part, vis):
        cfg = ACTConfig.load(store.run_dir / "config.json")
        valid = {
            i: store.load(i, S.inputs_from_demo(cfg, Dataset.open(ds).demo(i)).key) is not None
            for i in IDS
        }
        expect = {i: not (cfg.variant == "particles" and i == "demo1") for i in IDS}
        assert valid == expect, cfg.variant
    rep = store_run_series(part.run_dir, ds, progress=False)
    assert rep.computed == ["demo1"] and sorted(rep.kept) == ["demo0", "demo2", "demo3"]
    after = _stamps(part)
    assert [n for n in after if after[n] != before["particles"][n]] == ["demo1.npz"]
    assert part.index()["demos"]["demo1"]["revision"] == 1
    assert store_run_series(vis.run_dir, ds, progress=False).computed == []
    assert _stamps(vis) == before["vision"]


def test_policy_arrays_npz_gives_the_same_keys_as_the_dataset(ds, tmp_path):
    """The GPU machine computes series from a policy-arrays NPZ (MP4s kept as they are): its
    keys equal the inspector's, so what it stores is used as is."""
    from core.policy.configuration_act import ACTConfig
    from core.policy.dataset import save_npz

    npz = tmp_path / "arrays.npz"
    demos = load_demo_arrays(
        ds, ["train", "val", "test"], particles=True, cameras=["left", "right"], video_bytes=True
    )
    save_npz(npz, demos)
    arrays = {d.demo_id: d for d in load_npz(npz, cameras=(), keep_videos=True)}
    for variant in ("particles", "vision"):
        cfg = ACTConfig.load(ds / "runs" / variant / "config.json")
        for i in IDS:
            a = S.inputs_from_arrays(cfg, arrays[i]).key
            assert a == S.inputs_from_demo(cfg, Dataset.open(ds).demo(i)).key, (variant, i)
    # and from the NPZ alone, every stored series is found valid
    rep = store_run_series(ds / "runs" / "vision", npz, progress=False)
    assert rep.computed == [] and sorted(rep.kept) == IDS


def test_partial_series_start_at_the_viewed_frame_and_follow_it(ds):
    run = load_run(ds / "runs" / "particles")
    demo = Dataset.open(ds).demo("demo0")
    inputs = S.inputs_from_demo(run.config, demo)
    full = S.compute_series(run, "particles", inputs, batch_size=4)
    seen: list[S.ChunkSeries] = []
    focus = {"t": 13}

    def on_partial(p: S.ChunkSeries) -> None:
        seen.append(p)
        if len(seen) == 2:
            focus["t"] = 25  # the person scrubs to the end

    got = S.compute_series(
        run,
        "p",
        inputs,
        batch_size=4,
        on_partial=on_partial,
        partial_every_s=0,
        focus=lambda: focus["t"],
    )
    assert np.flatnonzero(seen[0].have).tolist() == [11, 12, 13, 14]
    assert np.flatnonzero(seen[1].have).tolist() == [9, 10, 11, 12, 13, 14, 15, 16]
    third = set(np.flatnonzero(seen[2].have)) - set(np.flatnonzero(seen[1].have))
    assert third == {22, 23, 24, 25}  # spreading from the new frame
    for p in seen:
        assert not p.complete and p.chunk_at(0) is None and p.chunk_at(13) is not None
        np.testing.assert_allclose(p.chunks[p.have], full.chunks[p.have], atol=1e-6)
        np.testing.assert_allclose(p.l1_end[p.have], full.l1_end[p.have], atol=1e-6)
        assert p.numbers()["l1_k_mean_e3"] == pytest.approx(full.l1_end[p.have].mean() * 1e3)
    assert got.complete and np.allclose(got.chunks, full.chunks, atol=1e-6)


def test_vectorised_chunks_and_indices_equal_the_per_frame_ones():
    poses = np.random.default_rng(1).normal(size=(9, 16))
    hc = S.human_chunks(poses, 4)
    chunks = np.random.default_rng(2).normal(size=(9, 4, 16))
    l1 = S.l1_end_series(chunks, poses)
    for t in range(9):
        np.testing.assert_array_equal(hc[t], S.human_chunk(poses, t, 4))
        assert l1[t] == pytest.approx(S.l1_end_of_chunk(chunks[t], poses, t), abs=1e-12)
    idx, pad = all_chunk_indices(9, 4)
    for t in range(9):
        i, p = chunk_indices(9, t, 4)
        np.testing.assert_array_equal(idx[t], i)
        np.testing.assert_array_equal(pad[t], p)


def test_cli_series_computes_what_is_missing(ds):
    store = SeriesStore(ds / "runs" / "particles")
    (store.dir / "demo3.npz").unlink()
    r = CliRunner().invoke(app, ["series", str(store.run_dir), str(ds)])
    assert r.exit_code == 0, r.output
    assert "1 computed, 3 already stored, 0 skipped" in r.output
    r = CliRunner().invoke(
        app, ["series", str(store.run_dir), str(ds), "--force", "--demos", "demo0"]
    )
    assert r.exit_code == 0 and "1 computed, 0 already stored" in r.output, r.output
    index = json.loads((store.dir / "index.json").read_text())
    assert sorted(index["demos"]) == IDS and index["demos"]["demo0"]["device"] == "cpu"


def test_an_unreadable_stored_file_is_recomputed_not_trusted(ds):
    store = SeriesStore(ds / "runs" / "particles")
    (store.dir / "demo2.npz").write_bytes(b"not an npz")
    rep = store_run_series(store.run_dir, ds, progress=False)
    assert rep.computed == ["demo2"]


def test_the_weights_key_is_remembered_per_file_stamps(ds):
    """Hashing full-size weights takes seconds: the key is kept in series/weights_key.json
    for the files' (mtime, size) and used while they match; new stamps are hashed again."""
    from core.policy import series_store

    run_dir = ds / "runs" / "vision"
    real = weights_key(run_dir)
    side = run_dir / "series" / series_store.WEIGHTS_KEY_FILE
    doc = json.loads(side.read_text())
    side.write_text(json.dumps({**doc, "key": "remembered"}))
    series_store._hash_files.cache_clear()
    assert weights_key(run_dir) == "remembered"  # read, not hashed
    (run_dir / "model.safetensors").touch()
    assert weights_key(run_dir) == real
    assert json.loads(side.read_text())["key"] == real
