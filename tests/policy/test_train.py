"""Training: the loss falls on a fixed batch; the loop writes a run and resumes it."""

from __future__ import annotations

import json

import pytest
import torch

from core.policy.checkpoint import CheckpointMismatchError
from core.policy.configuration_act import ACTConfig
from core.policy.dataset import ChunkDataset, training_stats
from core.policy.modeling_act import ACTPolicy
from core.policy.train import TrainOptions, make_optimizer, train


@pytest.mark.parametrize("variant", ["particles", "vision"])
def test_few_steps_lower_the_loss_on_a_fixed_batch(tiny_demos, variant):
    torch.manual_seed(0)
    train_demos, _, _ = tiny_demos
    cfg = ACTConfig.tiny(variant, dropout=0.0)
    policy = ACTPolicy(cfg)
    policy.normalizer.set_stats(training_stats(train_demos, cfg.min_std, variant == "particles"))
    data = ChunkDataset(train_demos, cfg.chunk_size, variant, cfg.cameras)
    step = 11 if variant == "particles" else 40  # few samples: ResNet-18 is slow on CPU
    batch = data.gather(torch.arange(0, len(data), step))
    opt = make_optimizer(policy, cfg)
    policy.train()
    first = float(policy(batch)["loss"].detach())
    for _ in range(12):
        loss = policy(batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    last = float(policy(batch)["loss"].detach())
    assert last < 0.7 * first


def test_optimizer_groups_and_defaults():
    cfg = ACTConfig.tiny("vision", lr=2e-5, lr_backbone=1e-6)
    policy = ACTPolicy(cfg)
    opt = make_optimizer(policy, cfg)
    assert isinstance(opt, torch.optim.AdamW)
    assert [g["lr"] for g in opt.param_groups] == [2e-5, 1e-6]
    assert all(g["weight_decay"] == cfg.weight_decay for g in opt.param_groups)
    n_backbone = sum(p.numel() for p in policy.obs_encoder.backbone.parameters())
    assert sum(p.numel() for p in opt.param_groups[1]["params"]) == n_backbone


def test_train_writes_a_run_and_resumes(tiny_demos, tmp_path):
    train_demos, val_demos, _ = tiny_demos
    cfg = ACTConfig.tiny("particles")
    out = tmp_path / "run"
    opts = TrainOptions(steps=6, batch_size=4, eval_every=3, progress=False, seed=1)
    res = train(cfg, train_demos, val_demos, out, opts)
    for name in (
        "config.json",
        "stats.json",
        "model.safetensors",
        "last.safetensors",
        "optimizer.safetensors",
        "curves.csv",
        "curves.png",
        "train.json",
    ):
        assert (out / name).is_file(), name
    assert res.steps == 6 and len(res.history) == 2
    assert res.best_val_loss == min(r["val_loss"] for r in res.history)
    lines = (out / "curves.csv").read_text().splitlines()
    assert lines[0].startswith("step,train_loss") and len(lines) == 3
    stats = json.loads((out / "stats.json").read_text())
    assert len(stats["action"]["mean"]) == 16 and len(stats["particles"]["std"]) == 3

    resumed = train(
        cfg,
        train_demos,
        val_demos,
        out,
        TrainOptions(steps=9, batch_size=4, eval_every=3, progress=False, resume=True, seed=1),
    )
    assert resumed.steps == 9
    assert [r["step"] for r in resumed.history] == [3.0, 6.0, 9.0]
    assert json.loads((out / "train.json").read_text())["steps"] == 9

    with pytest.raises(CheckpointMismatchError, match="config"):
        train(
            ACTConfig.tiny("particles", dim_model=16, n_heads=2),
            train_demos,
            val_demos,
            out,
            TrainOptions(steps=12, batch_size=4, progress=False, resume=True),
        )


def test_time_limit_stops_early(tiny_demos, tmp_path):
    train_demos, val_demos, _ = tiny_demos
    res = train(
        ACTConfig.tiny("particles"),
        train_demos,
        val_demos,
        tmp_path / "r",
        TrainOptions(steps=10_000, batch_size=2, eval_every=1000, progress=False, time_limit_s=0.5),
    )
    assert 0 < res.steps < 10_000 and (tmp_path / "r" / "model.safetensors").is_file()
