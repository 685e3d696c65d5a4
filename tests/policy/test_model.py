"""ACT model: shapes, padding mask, save/load round trip, config mismatch, config JSON."""

from __future__ import annotations

import pytest
import torch

from core.policy.checkpoint import CheckpointMismatchError, load_weights, save_weights
from core.policy.configuration_act import ACTConfig, ConfigError
from core.policy.modeling_act import ACTPolicy, resnet_feature_size


def _batch(cfg: ACTConfig, b: int = 3, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    batch = {
        "proprio": torch.randn(b, 16, generator=g),
        "actions": torch.randn(b, cfg.chunk_size, 16, generator=g),
        "action_is_pad": torch.zeros(b, cfg.chunk_size, dtype=torch.bool),
    }
    if cfg.variant == "particles":
        batch["particles"] = torch.randn(b, cfg.n_particles, 3, generator=g)
    else:
        shape = (b, len(cfg.cameras), cfg.image_height, cfg.image_width, 3)
        batch["images"] = torch.randint(0, 256, shape, generator=g, dtype=torch.uint8)
    return batch


@pytest.mark.parametrize("variant", ["particles", "vision"])
def test_shapes(variant):
    cfg = ACTConfig.tiny(variant)
    policy = ACTPolicy(cfg)
    batch = _batch(cfg)
    out = policy(batch)
    assert out["loss"].shape == () and torch.isfinite(out["loss"])
    assert out["kl"] >= 0 and out["l1"] > 0
    policy.eval()
    obs = {k: batch[k] for k in ("particles", "images") if k in batch}
    pred = policy.predict(batch["proprio"], **obs)
    assert pred.shape == (3, cfg.chunk_size, 16) and pred.dtype == torch.float32
    # the vision variant sees V * h * w tokens from one shared backbone
    if variant == "vision":
        tokens, pos = policy.obs_encoder(torch.zeros(1, 2, 3, 64, 64))
        n = 2 * resnet_feature_size(64) ** 2
        assert tokens.shape == (1, n, cfg.dim_model) and pos.shape == (n, cfg.dim_model)


def test_wrong_image_shape_is_a_clear_error():
    cfg = ACTConfig.tiny("vision")
    policy = ACTPolicy(cfg).eval()
    with pytest.raises(ValueError, match="expects"):
        policy.predict(torch.zeros(1, 16), images=torch.zeros(1, 2, 32, 32, 3, dtype=torch.uint8))


def test_padding_mask_respected():
    cfg = ACTConfig.tiny("particles", dropout=0.0)
    policy = ACTPolicy(cfg).eval()
    batch = _batch(cfg)
    batch["action_is_pad"][:, 12:] = True
    ref = policy(batch)
    changed = dict(batch)
    changed["actions"] = batch["actions"].clone()
    changed["actions"][:, 12:] += 100.0  # garbage in padded steps: ignored by encoder and loss
    out = policy(changed)
    torch.testing.assert_close(out["loss"], ref["loss"])
    torch.testing.assert_close(out["kl"], ref["kl"])
    # a change in a non-padded step does change the loss
    changed["actions"][:, 3] += 1.0
    assert not torch.allclose(policy(changed)["loss"], ref["loss"])


def test_all_padded_but_first_counts_only_first_step():
    cfg = ACTConfig.tiny("particles", dropout=0.0, kl_weight=0.0)
    policy = ACTPolicy(cfg).eval()
    batch = _batch(cfg, b=1)
    batch["action_is_pad"][:, 1:] = True
    with torch.no_grad():
        out = policy(batch)
        # recompute the L1 of step 0 alone with the same (posterior-mean) latent
        n = policy.normalizer
        mu, _ = policy._encode_latent(
            n.proprio(batch["proprio"]), n.action(batch["actions"]), batch["action_is_pad"]
        )
        obs, pos = policy._observation(batch["particles"], None)
        pred = policy._decode(mu, n.proprio(batch["proprio"]), obs, pos)
        expect = (pred[:, 0] - n.action(batch["actions"])[:, 0]).abs().mean()
    torch.testing.assert_close(out["l1"], expect)


def test_save_load_round_trip(tmp_path):
    for variant in ("particles", "vision"):
        cfg = ACTConfig.tiny(variant)
        a = ACTPolicy(cfg)
        a.normalizer.set_stats(
            {
                "proprio": {"mean": [0.1] * 16, "std": [0.5] * 16},
                "action": {"mean": [0.2] * 16, "std": [0.3] * 16},
                "particles": {"mean": [0.0, 0.1, 0.2], "std": [1.0, 2.0, 3.0]},
            }
        )
        path = tmp_path / f"{variant}.safetensors"
        save_weights(path, a, cfg)
        b = ACTPolicy(cfg)
        load_weights(path, b, cfg)
        a.eval(), b.eval()
        batch = _batch(cfg)
        obs = {k: batch[k] for k in ("particles", "images") if k in batch}
        torch.testing.assert_close(
            a.predict(batch["proprio"], **obs), b.predict(batch["proprio"], **obs), rtol=0, atol=0
        )
        assert torch.equal(b.normalizer.action_std, torch.full((16,), 0.3))


def test_checkpoint_from_another_config_is_a_clear_error(tmp_path):
    cfg = ACTConfig.tiny("particles")
    path = tmp_path / "m.safetensors"
    save_weights(path, ACTPolicy(cfg), cfg)
    other = ACTConfig.tiny("particles", dim_model=64)
    with pytest.raises(CheckpointMismatchError, match="dim_model"):
        load_weights(path, ACTPolicy(other), other)
    with pytest.raises(CheckpointMismatchError, match="variant"):
        load_weights(path, ACTPolicy(ACTConfig.tiny("vision")), ACTConfig.tiny("vision"))
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointMismatchError, match="bad.safetensors"):
        load_weights(bad, ACTPolicy(cfg), cfg)


def test_config_defaults_and_json(tmp_path):
    cfg = ACTConfig()
    assert (cfg.dim_model, cfg.n_heads, cfg.dim_feedforward) == (512, 8, 3200)
    assert (cfg.n_encoder_layers, cfg.n_decoder_layers, cfg.chunk_size) == (4, 7, 20)
    assert (cfg.latent_dim, cfg.kl_weight, cfg.lr, cfg.weight_decay) == (32, 10.0, 1e-5, 1e-4)
    assert cfg.dropout == 0.1 and cfg.lr_backbone == 1e-5
    v = ACTConfig(variant="vision", image_height=240)
    assert ACTConfig.from_json(v.to_json()) == v
    path = tmp_path / "config.json"
    v.save(path)
    assert ACTConfig.load(path) == v
    with pytest.raises(ConfigError, match="variant"):
        ACTConfig(variant="lidar")
    path.write_text('{"variant": "particles", "dim_modle": 3}')
    with pytest.raises(ConfigError, match="config.json.*dim_modle"):
        ACTConfig.load(path)


def test_predict_is_deterministic_without_the_cvae_encoder():
    """`predict` is a pure function of its inputs in eval mode (needed for graph replay)."""
    cfg = ACTConfig.tiny("particles")
    policy = ACTPolicy(cfg).eval()
    batch = _batch(cfg, b=1)
    with torch.no_grad():
        a = policy.predict(batch["proprio"], batch["particles"])
        b = policy.predict(batch["proprio"], batch["particles"])
    assert torch.equal(a, b)
    # the CVAE encoder is unused at inference: dropping it leaves predictions unchanged
    policy.drop_vae_encoder()
    with torch.no_grad():
        assert torch.equal(policy.predict(batch["proprio"], batch["particles"]), a)
