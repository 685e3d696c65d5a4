"""The RGB-D ACT variant: wrist depth stored losslessly (16-bit PNGs), validated on load, fed to a
4-channel ResNet-18 stem; it trains, and its output depends on the depth channel."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from policy_demos import make_demo
from typer.testing import CliRunner

from app.cli import app
from core.data.errors import DemoFormatError
from core.data.store import Dataset
from core.data.wrist_cameras import import_wrist, write_wrist_cameras
from core.data.wrist_depth import depth_dir, metres_to_mm, write_depth_frames
from core.policy.configuration_act import ACTConfig
from core.policy.dataset import (
    ChunkDataset,
    PolicyDataError,
    load_demo_arrays,
    load_npz,
    save_npz,
    training_stats,
)
from core.policy.modeling_act import ACTPolicy
from core.policy.run import load_run, predict_chunks
from core.policy.train import make_optimizer
from core.sim.playback import PlaybackResult

ROPE = {"length": 0.4, "radius": 0.005, "name": "rope_a"}


def _depth(n: int, seed: int, h: int = 24, w: int = 32) -> np.ndarray:
    """Full-range uint16 depth: noise in the low bits, a few large and zero values."""
    rng = np.random.default_rng(seed)
    d = rng.integers(100, 1500, size=(n, h, w)).astype(np.uint16)
    d[:, 0, 0] = 65535  # the largest value a 16-bit PNG holds
    d[:, 1, :5] = 0  # no measurement
    return d


def _frames(n: int, h: int = 24, w: int = 32) -> np.ndarray:
    return np.full((n, h, w, 3), 90, np.uint8)


def _store(root, n_frames: int = 24):
    ds = Dataset.create(root, ropes={"rope_a": ROPE})
    for i, split in enumerate(["train", "val", "test"]):
        d = make_demo(f"demo{i}", split, n_frames, i)
        demo = ds.add_demo(
            d.demo_id,
            "rope_a",
            split,
            "synthetic",
            d.poses.astype(np.float64),
            wrist={"left": _frames(n_frames), "right": _frames(n_frames)},
            wrist_depth={"left": _depth(n_frames, i), "right": _depth(n_frames, 10 + i)},
        )
        PlaybackResult(
            particles=d.particles,
            gripper_poses=np.zeros((n_frames, 2, 7), np.float32),
            openness=np.ones((n_frames, 2), np.float32),
            grasped=np.zeros((n_frames, 2), bool),
        ).save(demo.derived_dir / "playback.npz")
    return ds


def test_depth_round_trips_bit_exactly(tmp_path):
    ds = _store(tmp_path / "ds")
    demo = ds.demo("demo0")
    assert demo.wrist_depth_cameras() == ["left", "right"]
    assert demo.wrist_cameras() == ["left", "right"]  # depth folders are not RGB streams
    np.testing.assert_array_equal(demo.wrist_depth("left"), _depth(24, 0))
    assert demo.wrist_depth("left").dtype == np.uint16
    arrays = load_demo_arrays(
        ds.path, ["train", "val"], particles=True, cameras=["left", "right"], depth=True
    )
    np.testing.assert_array_equal(arrays[1].depth["right"], _depth(24, 11))
    save_npz(tmp_path / "a.npz", arrays)
    back = load_npz(tmp_path / "a.npz", ["val"])
    np.testing.assert_array_equal(back[0].depth["right"], _depth(24, 11))
    # what the rgbd policy is fed: the stored millimetres (clipped only beyond 32.767 m)
    data = ChunkDataset(back, 5, "rgbd", ("left", "right"))
    batch = data.gather(torch.arange(len(data)))
    want = np.minimum(np.stack([_depth(24, 1), _depth(24, 11)], axis=1), 32767)
    np.testing.assert_array_equal(batch["depth"].numpy(), want)
    # carried at a lower size (policy-arrays --depth-size): nearest neighbour, values kept
    from core.policy.dataset import resize_depth

    half = resize_depth(_depth(24, 3), 12, 16)
    assert half.dtype == np.uint16 and set(np.unique(half)) <= set(np.unique(_depth(24, 3)))
    np.testing.assert_array_equal(resize_depth(resize_depth(half, 24, 32), 12, 16), half)
    # metres -> mm: rounded, invalid values are 0
    mm = metres_to_mm(np.array([0.0004, 0.0006, 1.2345, -1.0, np.nan, 70.0]))
    np.testing.assert_array_equal(mm, [0, 1, 1234, 0, 0, 0])


def test_bad_depth_is_a_clear_error(tmp_path):
    import cv2

    ds = _store(tmp_path / "ds")
    folder = ds.demo("demo0").wrist_depth_path("left")
    cv2.imwrite(str(folder / "000003.png"), np.zeros((24, 32), np.uint8))  # 8-bit
    with pytest.raises(DemoFormatError, match=r"000003\.png.*16-bit"):
        ds.demo("demo0").wrist_depth("left")
    with pytest.raises(DemoFormatError, match=r"000003\.png"):
        load_demo_arrays(ds.path, ["train"], particles=False, cameras=["left"], depth=True)
    (folder / "000003.png").unlink()
    with pytest.raises(DemoFormatError, match=r"000003\.png: missing frame"):
        ds.demo("demo0").wrist_depth("left")
    folder = ds.demo("demo1").wrist_depth_path("right")
    cv2.imwrite(str(folder / "000005.png"), np.zeros((24, 30), np.uint16))
    with pytest.raises(DemoFormatError, match=r"000005\.png: frame is 30x24, expected 32x24"):
        ds.demo("demo1").wrist_depth("right")
    (folder / "000023.png").unlink()
    with pytest.raises(DemoFormatError, match="23 depth frames but the trajectory has 24"):
        ds.demo("demo1").wrist_depth("right")
    # an NPZ without depth cannot feed the rgbd variant
    arrays = load_demo_arrays(ds.path, ["test"], particles=True, cameras=["left"])
    save_npz(tmp_path / "nodepth.npz", arrays)
    from core.policy.dataset import load_split

    with pytest.raises(PolicyDataError, match="no depth"):
        load_split(
            tmp_path / "nodepth.npz", ["test"], particles=False, cameras=["left"], depth=True
        )


def test_import_wrist_takes_depth_and_refuses_a_bad_one(tmp_path):
    from core.synth.wrist import wrist_calibration

    ds = _store(tmp_path / "ds")
    demo = ds.demo("demo2")
    src = tmp_path / "wrist_in"
    src.mkdir()
    cams = [c for c in wrist_calibration(32, 24)]
    write_wrist_cameras(src / "cameras.json", cams)
    from core.data.video import write_mp4

    for c in cams:
        write_mp4(src / f"{c.name}.mp4", _frames(24), fps=30)
    new = _depth(24, 77)
    write_depth_frames(depth_dir(src, "left"), new)
    write_depth_frames(depth_dir(src, "right"), new[:, :, :16].copy())  # wrong size
    before = demo.wrist_depth("left")
    r = CliRunner().invoke(
        app, ["import-wrist", str(src), "-d", str(ds.path), "--demo", "demo2", "--replace"]
    )
    assert r.exit_code == 1 and "right_depth" in r.output and "expected 32x24" in r.output
    np.testing.assert_array_equal(demo.wrist_depth("left"), before)  # nothing written
    write_depth_frames(depth_dir(src, "right"), new)
    import_wrist(demo, src, replace=True)
    np.testing.assert_array_equal(demo.wrist_depth("left"), new)
    np.testing.assert_array_equal(demo.wrist_depth("right"), new)


def _tiny_rgbd(**kw) -> ACTConfig:
    return ACTConfig.tiny("rgbd", dropout=0.0, **kw)


def test_rgbd_loss_falls_on_a_fixed_batch():
    torch.manual_seed(0)
    demos = [make_demo(f"d{i}", "train", 30, i, ("left", "right"), depth=True) for i in range(3)]
    cfg = _tiny_rgbd()
    policy = ACTPolicy(cfg)
    stats = training_stats(demos, cfg.min_std, False, ("left", "right"), cfg.depth_max_m)
    policy.normalizer.set_stats(stats)
    assert stats["depth"]["mean"][0] == pytest.approx(np.mean([0.4, 0.15]), abs=0.15)
    assert policy.obs_encoder.backbone[0].in_channels == 4
    data = ChunkDataset(demos, cfg.chunk_size, "rgbd", cfg.cameras)
    batch = data.gather(torch.arange(0, len(data), 9))
    assert batch["depth"].shape == (len(batch["proprio"]), 2, 64, 64)
    opt = make_optimizer(policy, cfg)
    policy.train()
    first = float(policy(batch)["loss"].detach())
    for _ in range(12):
        loss = policy(batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(policy(batch)["loss"].detach()) < 0.7 * first


def test_depth_channel_matters():
    torch.manual_seed(0)
    cfg = _tiny_rgbd()
    policy = ACTPolicy(cfg).eval()
    g = torch.Generator().manual_seed(1)
    proprio = torch.randn(2, 16, generator=g)
    images = torch.randint(0, 256, (2, 2, 64, 64, 3), generator=g, dtype=torch.uint8)
    depth = torch.randint(100, 1500, (2, 2, 64, 64), generator=g).float()
    a = policy.predict(proprio, images=images, depth=depth)
    b = policy.predict(proprio, images=images, depth=depth.flip(-1))
    assert (a - b).abs().max() > 1e-4  # only the depth changed
    with pytest.raises(ValueError, match="needs `depth`"):
        policy.predict(proprio, images=images)
    with pytest.raises(ValueError, match="depth must be"):
        policy.predict(proprio, images=images, depth=depth[:, :1])
    # through the stem's 4th channel: with its filters zeroed, depth no longer matters
    with torch.no_grad():
        policy.obs_encoder.backbone[0].weight[:, 3] = 0.0
    a = policy.predict(proprio, images=images, depth=depth)
    b = policy.predict(proprio, images=images, depth=depth.flip(-1))
    torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_backbone_weights_give_depth_the_mean_rgb_filter(tmp_path):
    from safetensors.torch import save_file
    from torchvision.models import resnet18

    net = resnet18(weights=None)
    state = {k: v.contiguous() for k, v in net.state_dict().items()}
    save_file(state, tmp_path / "r18.safetensors")
    policy = ACTPolicy(_tiny_rgbd())
    policy.obs_encoder.load_backbone_weights(tmp_path / "r18.safetensors")
    w = policy.obs_encoder.backbone[0].weight
    torch.testing.assert_close(w[:, :3], state["conv1.weight"])
    torch.testing.assert_close(w[:, 3], state["conv1.weight"].mean(dim=1))


def test_cli_trains_and_predicts_rgbd_from_a_store(tmp_path):
    ds = _store(tmp_path / "ds")
    args = ["train", str(ds.path), "--out", "r", "--variant", "rgbd", "--tiny", "--steps", "3"]
    r = CliRunner().invoke(app, [*args, "--eval-every", "3", "--batch-size", "4"])
    assert r.exit_code == 0, r.output
    run = load_run(ds.path / "runs" / "r")
    assert run.config.variant == "rgbd" and "depth" in run.policy.normalizer.stats_dict()
    demo = ds.demo("demo2")
    chunks = predict_chunks(run, demo, [0, 5])
    assert chunks.shape == (2, run.config.chunk_size, 16) and np.isfinite(chunks).all()
    r = CliRunner().invoke(app, ["eval", str(ds.path / "runs" / "r"), str(ds.path), "--no-timing"])
    assert r.exit_code == 0, r.output
    assert "rgbd on test (1 demos)" in r.output
