"""Training: the loss falls on a fixed batch; the loop writes a run; a resumed run equals an
uninterrupted one."""

from __future__ import annotations

import json

import pytest
import torch

from core.policy.checkpoint import CheckpointMismatchError, read_weights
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


def test_train_writes_a_run_and_refuses_another_config_on_resume(tiny_demos, tmp_path):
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

    with pytest.raises(CheckpointMismatchError, match="config"):
        train(
            ACTConfig.tiny("particles", dim_model=16, n_heads=2),
            train_demos,
            val_demos,
            out,
            TrainOptions(steps=12, batch_size=4, progress=False, resume=True),
        )


def _tensors(path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    return load_file(str(path))


def _curves(path) -> list[dict[str, str]]:
    import csv

    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k != "elapsed_s"} for row in csv.DictReader(fh)]


def test_six_steps_resumed_to_nine_equal_nine_steps(tiny_demos, tmp_path):
    """Stopping after 6 steps and resuming to 9 gives the very run 9 steps in one go give:
    the same weights (last and best), the same optimiser state (AdamW moments and step
    counts) and the same curves. Exact equality: one CPU thread, the same operations in the
    same order, so every float matches if resume restores everything the step depends on
    (weights, optimiser, sample generator, dropout/latent-noise generator)."""
    train_demos, val_demos, _ = tiny_demos
    cfg = ACTConfig.tiny("particles")  # dropout 0.1: the noise generator matters too

    def opts(steps: int, resume: bool = False) -> TrainOptions:
        return TrainOptions(
            steps=steps, batch_size=4, eval_every=3, progress=False, seed=1, resume=resume
        )

    whole, parts = tmp_path / "whole", tmp_path / "parts"
    train(cfg, train_demos, val_demos, whole, opts(9))
    train(cfg, train_demos, val_demos, parts, opts(6))
    after6 = _tensors(parts / "last.safetensors")
    resumed = train(cfg, train_demos, val_demos, parts, opts(9, resume=True))
    assert resumed.steps == 9
    assert [r["step"] for r in resumed.history] == [3.0, 6.0, 9.0]
    assert json.loads((parts / "train.json").read_text())["steps"] == 9

    for name in ("last.safetensors", "model.safetensors", "optimizer.safetensors"):
        a, b = _tensors(whole / name), _tensors(parts / name)
        assert sorted(a) == sorted(b), name
        differ = [k for k in a if not torch.equal(a[k], b[k])]
        assert not differ, f"{name}: {len(differ)} tensors differ, e.g. {differ[:3]}"
    moments = [k for k in _tensors(whole / "optimizer.safetensors") if k.endswith("exp_avg_sq")]
    assert moments, "the optimiser file holds no AdamW state"
    # the last three steps really trained (the comparison is not between untouched copies)
    last = _tensors(whole / "last.safetensors")
    assert any(not torch.equal(last[k], after6[k]) for k in last)
    assert _curves(whole / "curves.csv") == _curves(parts / "curves.csv")
    w_cfg = read_weights(parts / "last.safetensors")[1]
    assert w_cfg is not None and w_cfg.diff(cfg) == {}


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


def test_deadline_and_patience_stop_a_run(tiny_demos, tmp_path):
    import time

    train_demos, val_demos, _ = tiny_demos
    past = TrainOptions(steps=50, batch_size=2, eval_every=5, progress=False, deadline_unix=1.0)
    res = train(ACTConfig.tiny("particles"), train_demos, val_demos, tmp_path / "a", past)
    assert res.steps == 1 and (tmp_path / "a" / "model.safetensors").is_file()
    # lr 0: the validation loss never improves on the first, so 2 more validations end the run
    still = ACTConfig.tiny("particles", lr=0.0, dropout=0.0)
    opts = TrainOptions(steps=50, batch_size=2, eval_every=2, progress=False, patience=2)
    opts.deadline_unix = time.time() + 600
    res = train(still, train_demos, val_demos, tmp_path / "b", opts)
    assert res.steps == 6 and res.best_step == 2 and len(res.history) == 3
