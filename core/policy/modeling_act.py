"""ACT (Action Chunking with Transformers) as a CVAE, with a particle, wrist RGB or RGB-D encoder.

Written for CUDA-graph capture and `torch.compile(mode="reduce-overhead")`: `predict` creates no
CPU tensors, has no data-dependent control flow and keeps every shape static; position
encodings and the zero latent are buffers. Post-norm transformer (as DETR/ACT), the last decoder
layer's output feeds a linear action head.

Inputs are raw (un-normalised) arrays; the z-scoring statistics are buffers of `normalizer`, so a
checkpoint carries them. Images: (B, V, H, W, 3) uint8 or floats in [0, 1]; depth (rgbd):
(B, V, H, W) millimetres as stored (core.data.wrist_depth), any integer or float dtype.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from core.policy.configuration_act import ACTConfig
from core.policy.normalize import Normalizer


def sinusoid_1d(n_positions: int, dim: int) -> torch.Tensor:
    """(n_positions, dim) sine/cosine table (Vaswani et al.), float32."""
    pos = torch.arange(n_positions, dtype=torch.float64)[:, None]
    i = torch.arange(dim // 2, dtype=torch.float64)[None, :]
    angle = pos / torch.pow(10000.0, 2 * i / dim)
    table = torch.zeros(n_positions, dim, dtype=torch.float64)
    table[:, 0::2] = torch.sin(angle)
    table[:, 1::2] = torch.cos(angle)
    return table.float()


def sinusoid_2d(height: int, width: int, dim: int, temperature: float = 10000.0) -> torch.Tensor:
    """(height*width, dim) DETR-style 2D sine encoding: half the channels for y, half for x."""
    half = dim // 2
    scale = 2 * math.pi
    y = (torch.arange(1, height + 1, dtype=torch.float64) / (height + 1e-6)) * scale
    x = (torch.arange(1, width + 1, dtype=torch.float64) / (width + 1e-6)) * scale
    dim_t = torch.arange(half, dtype=torch.float64)
    dim_t = temperature ** (2 * torch.div(dim_t, 2, rounding_mode="floor") / half)
    px = x[:, None] / dim_t  # (W, half)
    py = y[:, None] / dim_t  # (H, half)
    px = torch.stack((px[:, 0::2].sin(), px[:, 1::2].cos()), dim=2).flatten(1)
    py = torch.stack((py[:, 0::2].sin(), py[:, 1::2].cos()), dim=2).flatten(1)
    grid = torch.cat(
        (py[:, None, :].expand(height, width, half), px[None, :, :].expand(height, width, half)),
        dim=2,
    )
    return grid.reshape(height * width, dim).float()


def resnet_feature_size(n: int) -> int:
    """Spatial size of torchvision ResNet-18 layer4 output for an input of size n (stride 32)."""
    for _ in range(5):  # conv1, maxpool, layer2, layer3, layer4 each halve (ceil)
        n = (n + 1) // 2
    return n


class Attention(nn.Module):
    """Multi-head attention on scaled_dot_product_attention (fused kernels, capture-safe)."""

    def __init__(self, dim: int, n_heads: int, dropout: float) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.dropout = dropout
        self.q_proj = nn.Linear(dim, dim)
        self.k_proj = nn.Linear(dim, dim)
        self.v_proj = nn.Linear(dim, dim)
        self.out_proj = nn.Linear(dim, dim)

    def forward(
        self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        b, lq, d = q.shape
        lk = k.shape[1]
        h = self.n_heads
        q = self.q_proj(q).view(b, lq, h, d // h).transpose(1, 2)
        k = self.k_proj(k).view(b, lk, h, d // h).transpose(1, 2)
        v = self.v_proj(v).view(b, lk, h, d // h).transpose(1, 2)
        out = F.scaled_dot_product_attention(
            q, k, v, attn_mask=mask, dropout_p=self.dropout if self.training else 0.0
        )
        return self.out_proj(out.transpose(1, 2).reshape(b, lq, d))


class FeedForward(nn.Module):
    def __init__(self, dim: int, hidden: int, dropout: float) -> None:
        super().__init__()
        self.linear1 = nn.Linear(dim, hidden)
        self.linear2 = nn.Linear(hidden, dim)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.linear2(self.dropout(F.relu(self.linear1(x))))


class EncoderLayer(nn.Module):
    """Post-norm self-attention layer; the position encoding is added to queries and keys."""

    def __init__(self, cfg: ACTConfig) -> None:
        super().__init__()
        d = cfg.dim_model
        self.self_attn = Attention(d, cfg.n_heads, cfg.dropout)
        self.ff = FeedForward(d, cfg.dim_feedforward, cfg.dropout)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)
        self.drop1 = nn.Dropout(cfg.dropout)
        self.drop2 = nn.Dropout(cfg.dropout)

    def forward(
        self, x: torch.Tensor, pos: torch.Tensor, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        qk = x + pos
        x = self.norm1(x + self.drop1(self.self_attn(qk, qk, x, mask)))
        return self.norm2(x + self.drop2(self.ff(x)))


class DecoderLayer(nn.Module):
    """Post-norm decoder layer: self-attention over queries, cross-attention to the memory."""

    def __init__(self, cfg: ACTConfig) -> None:
        super().__init__()
        d = cfg.dim_model
        self.self_attn = Attention(d, cfg.n_heads, cfg.dropout)
        self.cross_attn = Attention(d, cfg.n_heads, cfg.dropout)
        self.ff = FeedForward(d, cfg.dim_feedforward, cfg.dropout)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)
        self.norm3 = nn.LayerNorm(d)
        self.drop1 = nn.Dropout(cfg.dropout)
        self.drop2 = nn.Dropout(cfg.dropout)
        self.drop3 = nn.Dropout(cfg.dropout)

    def forward(
        self, tgt: torch.Tensor, query_pos: torch.Tensor, memory: torch.Tensor, pos: torch.Tensor
    ) -> torch.Tensor:
        qk = tgt + query_pos
        tgt = self.norm1(tgt + self.drop1(self.self_attn(qk, qk, tgt)))
        tgt = self.norm2(tgt + self.drop2(self.cross_attn(tgt + query_pos, memory + pos, memory)))
        return self.norm3(tgt + self.drop3(self.ff(tgt)))


class ParticleEncoder(nn.Module):
    """(B, N, 3) normalised particles -> (B, N, d) tokens: MLP (GELU) + LayerNorm, 1D sine PE."""

    def __init__(self, cfg: ACTConfig) -> None:
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(3, cfg.particle_hidden_dim),
            nn.GELU(),
            nn.Linear(cfg.particle_hidden_dim, cfg.dim_model),
        )
        self.norm = nn.LayerNorm(cfg.dim_model)
        self.register_buffer("pos", sinusoid_1d(cfg.n_particles, cfg.dim_model), persistent=False)

    def forward(self, particles: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.norm(self.mlp(particles)), self.pos


class VisionEncoder(nn.Module):
    """One shared ResNet-18 over every view: layer4 -> 1x1 conv -> tokens, 2D sine PE per view.
    For rgbd the stem takes 4 channels (RGB + normalised depth); the rest is unchanged."""

    def __init__(self, cfg: ACTConfig) -> None:
        super().__init__()
        from torchvision.models import resnet18
        from torchvision.ops.misc import FrozenBatchNorm2d

        norm_layer = FrozenBatchNorm2d if cfg.frozen_backbone_bn else nn.BatchNorm2d
        net = resnet18(weights=None, norm_layer=norm_layer)
        self.in_channels = 4 if cfg.uses_depth else 3
        if self.in_channels != 3:
            net.conv1 = nn.Conv2d(
                self.in_channels, 64, kernel_size=7, stride=2, padding=3, bias=False
            )
        self.backbone = nn.Sequential(
            net.conv1,
            net.bn1,
            net.relu,
            net.maxpool,
            net.layer1,
            net.layer2,
            net.layer3,
            net.layer4,
        )
        self.proj = nn.Conv2d(512, cfg.dim_model, kernel_size=1)
        self.n_views = len(cfg.cameras)
        self.feat_h = resnet_feature_size(cfg.image_height)
        self.feat_w = resnet_feature_size(cfg.image_width)
        pos = sinusoid_2d(self.feat_h, self.feat_w, cfg.dim_model).repeat(self.n_views, 1)
        self.register_buffer("pos", pos, persistent=False)

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """images: (B, V, C, H, W) normalised -> (B, V*h*w, d) tokens and (V*h*w, d) PE."""
        b, v = images.shape[:2]
        feats = self.proj(self.backbone(images.flatten(0, 1)))  # (B*V, d, h, w)
        tokens = feats.flatten(2).transpose(1, 2)  # (B*V, h*w, d)
        return tokens.reshape(b, v * tokens.shape[1], tokens.shape[2]), self.pos

    def load_backbone_weights(self, path: str | Path) -> None:
        """Load torchvision ResNet-18 ImageNet weights from a local .safetensors or .pth file.

        A 4-channel stem (rgbd) takes the RGB filters as they are and, for depth, their mean
        over the three colour channels."""
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: backbone weights file not found")
        if p.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(p))
        else:
            state = torch.load(str(p), map_location="cpu", weights_only=True)
        names = ["conv1", "bn1", "relu", "maxpool", "layer1", "layer2", "layer3", "layer4"]
        mapped = {}
        for key, value in state.items():
            head = key.split(".")[0]
            if head in names:
                if key == "conv1.weight" and self.in_channels == 4 and value.shape[1] == 3:
                    value = torch.cat((value, value.mean(dim=1, keepdim=True)), dim=1)
                mapped[f"{names.index(head)}{key[len(head) :]}"] = value
        missing, _ = self.backbone.load_state_dict(mapped, strict=False)
        missing = [m for m in missing if not m.endswith("num_batches_tracked")]
        if missing:
            raise ValueError(f"{p}: not ResNet-18 weights; missing {missing[:5]}...")


class ACTPolicy(nn.Module):
    """ACT CVAE. `forward(batch)` returns the training losses; `predict` the raw action chunk."""

    def __init__(self, cfg: ACTConfig) -> None:
        super().__init__()
        self.config = cfg
        d = cfg.dim_model
        self.normalizer = Normalizer(
            cfg.state_dim,
            cfg.action_dim,
            cfg.variant == "particles",
            with_depth=cfg.uses_depth,
            depth_max_m=cfg.depth_max_m,
        )
        # CVAE encoder (training only): [CLS, proprio, actions] -> (mu, logvar) of z
        self.vae_cls = nn.Embedding(1, d)
        self.vae_proprio_proj = nn.Linear(cfg.state_dim, d)
        self.vae_action_proj = nn.Linear(cfg.action_dim, d)
        self.vae_layers = nn.ModuleList(EncoderLayer(cfg) for _ in range(cfg.n_vae_encoder_layers))
        self.vae_latent_proj = nn.Linear(d, 2 * cfg.latent_dim)
        self.register_buffer("vae_pos", sinusoid_1d(2 + cfg.chunk_size, d), persistent=False)
        # Policy
        self.latent_out_proj = nn.Linear(cfg.latent_dim, d)
        self.proprio_proj = nn.Linear(cfg.state_dim, d)
        self.extra_pos = nn.Embedding(2, d)  # learned PE of the latent and proprio tokens
        if cfg.variant == "particles":
            self.obs_encoder: nn.Module = ParticleEncoder(cfg)
        else:
            self.obs_encoder = VisionEncoder(cfg)
        self.encoder_layers = nn.ModuleList(EncoderLayer(cfg) for _ in range(cfg.n_encoder_layers))
        self.decoder_layers = nn.ModuleList(DecoderLayer(cfg) for _ in range(cfg.n_decoder_layers))
        self.decoder_norm = nn.LayerNorm(d)
        self.query_pos = nn.Embedding(cfg.chunk_size, d)
        self.action_head = nn.Linear(d, cfg.action_dim)
        self.register_buffer("zero_latent", torch.zeros(1, cfg.latent_dim), persistent=False)
        self._reset_parameters()

    def _reset_parameters(self) -> None:
        for name, p in self.named_parameters():
            if p.dim() > 1 and not name.startswith("obs_encoder.backbone"):
                nn.init.xavier_uniform_(p)

    # ----------------------------------------------------------------- parts
    def compute_dtype(self) -> torch.dtype:
        return self.action_head.weight.dtype

    def to_inference_dtype(self, dtype: torch.dtype) -> ACTPolicy:
        """Cast the network (not the normaliser, which stays float32) to `dtype` for inference."""
        for name, module in self.named_children():
            if name != "normalizer":
                module.to(dtype)
        for name in ("vae_pos", "zero_latent"):
            setattr(self, name, getattr(self, name).to(dtype))
        return self

    def drop_vae_encoder(self) -> ACTPolicy:
        """Free the CVAE encoder (unused at inference, where z = 0): less memory on the GPU."""
        for name in ("vae_cls", "vae_proprio_proj", "vae_action_proj", "vae_layers"):
            setattr(self, name, None)
        self.vae_latent_proj = None
        return self

    def backbone_parameters(self) -> list[nn.Parameter]:
        if isinstance(self.obs_encoder, VisionEncoder):
            return list(self.obs_encoder.backbone.parameters())
        return []

    def _observation(
        self,
        particles: torch.Tensor | None,
        images: torch.Tensor | None,
        depth: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        dtype = self.compute_dtype()
        cfg = self.config
        if cfg.variant == "particles":
            if particles is None:
                raise ValueError("the particle policy needs `particles` (B, N, 3)")
            return self.obs_encoder(self.normalizer.particles(particles).to(dtype))
        if images is None:
            raise ValueError(f"the {cfg.variant} policy needs `images` (B, V, H, W, 3)")
        if images.dim() != 5 or images.shape[-1] != 3:
            raise ValueError(f"images must be (B, V, H, W, 3), got {tuple(images.shape)}")
        want = (len(cfg.cameras), cfg.image_height, cfg.image_width)
        if tuple(images.shape[1:4]) != want:
            raise ValueError(
                f"images have shape {tuple(images.shape[1:4])} (V, H, W); this policy expects "
                f"{want}"
            )
        x = self.normalizer.images(images.permute(0, 1, 4, 2, 3))
        if cfg.uses_depth:
            if depth is None:
                raise ValueError("the rgbd policy needs `depth` (B, V, H, W) in millimetres")
            if tuple(depth.shape) != (images.shape[0], *want):
                raise ValueError(
                    f"depth must be (B, V, H, W) = {(images.shape[0], *want)}, "
                    f"got {tuple(depth.shape)}"
                )
            x = torch.cat((x, self.normalizer.depth(depth)), dim=2)
        return self.obs_encoder(x.to(dtype))

    def _encode_latent(
        self, proprio_n: torch.Tensor, actions_n: torch.Tensor, is_pad: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        b = proprio_n.shape[0]
        cls = self.vae_cls.weight.unsqueeze(0).expand(b, -1, -1)
        tokens = torch.cat(
            (cls, self.vae_proprio_proj(proprio_n).unsqueeze(1), self.vae_action_proj(actions_n)),
            dim=1,
        )
        keep = torch.cat((torch.ones_like(is_pad[:, :2]), ~is_pad), dim=1)  # True = attend
        mask = keep[:, None, None, :]
        x = tokens
        for layer in self.vae_layers:
            x = layer(x, self.vae_pos, mask)
        stats = self.vae_latent_proj(x[:, 0])
        return stats[:, : self.config.latent_dim], stats[:, self.config.latent_dim :]

    def _decode(self, latent: torch.Tensor, proprio_n: torch.Tensor, obs, obs_pos) -> torch.Tensor:
        b = proprio_n.shape[0]
        head = torch.stack((self.latent_out_proj(latent), self.proprio_proj(proprio_n)), dim=1)
        src = torch.cat((head, obs), dim=1)
        pos = torch.cat((self.extra_pos.weight, obs_pos), dim=0).unsqueeze(0)
        memory = src
        for layer in self.encoder_layers:
            memory = layer(memory, pos)
        query_pos = self.query_pos.weight.unsqueeze(0)
        tgt = torch.zeros_like(query_pos).expand(b, -1, -1)
        for layer in self.decoder_layers:
            tgt = layer(tgt, query_pos, memory, pos)
        return self.action_head(self.decoder_norm(tgt))  # (B, k, action_dim), normalised

    # ----------------------------------------------------------------- API
    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Training/validation losses: L1 over non-padded steps + kl_weight * KL.

        batch: proprio (B,16), actions (B,k,16), action_is_pad (B,k) bool, and particles
        (B,N,3) or images (B,V,H,W,3) (+ depth (B,V,H,W) mm for rgbd). In eval mode z is the
        posterior mean (deterministic).
        """
        if self.vae_layers is None:
            raise RuntimeError("the CVAE encoder was dropped; this policy can only predict")
        dtype = self.compute_dtype()
        proprio_n = self.normalizer.proprio(batch["proprio"]).to(dtype)
        actions_n = self.normalizer.action(batch["actions"]).to(dtype)
        is_pad = batch["action_is_pad"].bool()
        mu, logvar = self._encode_latent(proprio_n, actions_n, is_pad)
        if self.training:
            latent = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)
        else:
            latent = mu
        obs, obs_pos = self._observation(
            batch.get("particles"), batch.get("images"), batch.get("depth")
        )
        pred = self._decode(latent, proprio_n, obs, obs_pos).float()
        valid = (~is_pad).to(pred.dtype).unsqueeze(-1)
        n_valid = (valid.sum() * pred.shape[-1]).clamp_min(1.0)
        l1 = ((pred - actions_n.float()).abs() * valid).sum() / n_valid
        kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).float().sum(dim=1).mean()
        loss = l1 + self.config.kl_weight * kl
        return {"loss": loss, "l1": l1.detach(), "kl": kl.detach()}

    def predict(
        self,
        proprio: torch.Tensor,
        particles: torch.Tensor | None = None,
        images: torch.Tensor | None = None,
        depth: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Raw action chunk (B, k, action_dim) float32 with z = 0 (the prior mean)."""
        dtype = self.compute_dtype()
        proprio_n = self.normalizer.proprio(proprio).to(dtype)
        obs, obs_pos = self._observation(particles, images, depth)
        latent = self.zero_latent.expand(proprio.shape[0], -1)
        pred = self._decode(latent, proprio_n, obs, obs_pos)
        return self.normalizer.unaction(pred.float())
