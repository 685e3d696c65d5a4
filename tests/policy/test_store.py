"""Policy data from a real core.data store: playback particles, wrist MP4s, NPZ, CLI, run API."""

from __future__ import annotations

import json

import numpy as np
import pytest
from policy_demos import make_demo
from typer.testing import CliRunner

from app.cli import app
from core.data.store import Dataset
from core.policy.dataset import PolicyDataError, load_demo_arrays, load_npz, save_npz
from core.policy.run import load_run, predict_chunk, predict_chunks
from core.sim.playback import PlaybackResult

ROPE = {"length": 0.4, "radius": 0.005, "name": "rope_a"}


def _smooth_frames(n: int, seed: int) -> np.ndarray:
    """Gradients that survive lossy MP4 coding."""
    y, x = np.mgrid[0:32, 0:32]
    f = np.stack([(x * 8 + 4 * t + seed * 30) % 256 for t in range(n)]).astype(np.uint8)
    return np.stack([f, np.broadcast_to(y * 8, f.shape), 255 - f], axis=-1).astype(np.uint8)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "tiny"
    ds = Dataset.create(root, ropes={"rope_a": ROPE})
    for i, split in enumerate(["train", "train", "val", "test"]):
        d = make_demo(f"demo{i}", split, 26, i)
        frames = _smooth_frames(26, i)
        demo = ds.add_demo(
            d.demo_id,
            "rope_a",
            split,
            "synthetic",
            d.poses.astype(np.float64),
            wrist={"left": frames, "right": frames[:, ::-1].copy()},
        )
        n = len(d.poses)
        PlaybackResult(
            particles=d.particles,
            gripper_poses=np.zeros((n, 2, 7), np.float32),
            openness=np.ones((n, 2), np.float32),
            grasped=np.zeros((n, 2), bool),
        ).save(demo.derived_dir / "playback.npz")
    return root


def test_load_from_store_and_npz_round_trip(store, tmp_path):
    demos = load_demo_arrays(store, ["train"], particles=True, cameras=["left", "right"])
    assert [d.demo_id for d in demos] == ["demo0", "demo1"]
    assert demos[0].particles.shape == (26, 100, 3) and demos[0].frames["left"].shape == (
        26,
        32,
        32,
        3,
    )
    ref = make_demo("demo0", "train", 26, 0)
    np.testing.assert_allclose(demos[0].poses, ref.poses)
    np.testing.assert_allclose(demos[0].particles, ref.particles)
    # MP4s kept encoded in the NPZ decode to the same frames as the store's reader
    enc = load_demo_arrays(
        store, ["train", "test"], particles=True, cameras=["left"], video_bytes=True
    )
    assert enc[0].videos["left"][:4] != b"" and not enc[0].frames
    save_npz(tmp_path / "a.npz", enc)
    back = load_npz(tmp_path / "a.npz", ["train"])
    assert [d.demo_id for d in back] == ["demo0", "demo1"]
    np.testing.assert_array_equal(back[0].frames["left"], demos[0].frames["left"])
    np.testing.assert_array_equal(back[1].particles, demos[1].particles)
    assert [d.split for d in load_npz(tmp_path / "a.npz")] == ["train", "train", "test"]


def test_missing_playback_is_a_clear_error(tmp_path):
    ds = Dataset.create(tmp_path / "bare", ropes={"rope_a": ROPE})
    d = make_demo("x", "train", 22, 0)
    ds.add_demo("x", "rope_a", "train", "synthetic", d.poses.astype(np.float64))
    with pytest.raises(PolicyDataError, match="playback.npz.*ropetwin process"):
        load_demo_arrays(tmp_path / "bare", ["train"], particles=True)
    skipped: list[str] = []
    out = load_demo_arrays(
        tmp_path / "bare", ["train"], particles=True, skip_missing=True, skipped=skipped
    )
    assert out == [] and skipped == ["x"]


def test_cli_train_eval_and_predict_chunk(store):
    runner = CliRunner()
    for variant, size in (("particles", []), ("vision", ["--image-size", "32x32"])):
        r = runner.invoke(
            app,
            [
                "train",
                str(store),
                "--out",
                f"tiny_{variant}",
                "--tiny",
                "--variant",
                variant,
                "--steps",
                "3",
                "--eval-every",
                "3",
                "--batch-size",
                "4",
                *size,
            ],
        )
        assert r.exit_code == 0, r.output
        run = store / "runs" / f"tiny_{variant}"
        assert (run / "model.safetensors").is_file() and (run / "curves.png").is_file()
        r = runner.invoke(app, ["eval", str(run), str(store), "--split", "test", "--iters", "3"])
        assert r.exit_code == 0, r.output
        m = json.loads((run / "metrics.json").read_text())
        assert m["n_demos"] == 1 and m["variant"] == variant
        assert m["timing"][0]["mode"] == "eager" and len(m["l1_per_step_1e-3"]) == 20
        loaded = load_run(run)
        demo = Dataset.open(store).demo("demo3")
        chunk = predict_chunk(loaded, demo, 5)
        assert chunk.shape == (20, 16) and np.isfinite(chunk).all()
        with pytest.raises(IndexError):
            predict_chunk(loaded, demo, 26)
        # batched over frames (the inspector's series): the same chunks as one at a time
        frames = [0, 3, 5, 9, 25]
        many = predict_chunks(loaded, demo, frames, batch_size=2)
        one = np.stack([predict_chunk(loaded, demo, t) for t in frames])
        assert many.shape == (5, 20, 16)
        np.testing.assert_allclose(many, one, rtol=1e-4, atol=1e-5)
        with pytest.raises(IndexError):
            predict_chunks(loaded, demo, [1, 26])
    r = runner.invoke(app, ["eval", str(store / "runs" / "nope"), str(store)])
    assert r.exit_code == 1 and "not a policy run" in r.output
