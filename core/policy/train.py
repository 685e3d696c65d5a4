"""ACT training loop: AdamW, gradient clipping, best checkpoint by validation loss, resumable.

Writes into the run folder: config.json, stats.json, model.safetensors (best by val loss),
last.safetensors + optimizer.safetensors (to resume), curves.csv, curves.png, train.json.
Multi-GPU through torch DDP when started by `torchrun` (WORLD_SIZE > 1): NCCL on CUDA, gloo on
CPU; each rank draws its own random samples, rank 0 writes files.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from core.data.atomic import atomic_write_json
from core.policy.checkpoint import (
    CheckpointMismatchError,
    load_optimizer,
    load_weights,
    save_optimizer,
    save_weights,
)
from core.policy.configuration_act import VARIANTS, ACTConfig
from core.policy.configuration_train import AMP_MODES, TrainOptions
from core.policy.dataset import (
    ChunkDataset,
    DemoArrays,
    load_split,
    observation_kwargs,
    training_stats,
)
from core.policy.modeling_act import ACTPolicy

CURVE_FIELDS = (
    "step",
    "train_loss",
    "train_l1",
    "train_kl",
    "val_loss",
    "val_l1",
    "val_kl",
    "elapsed_s",
)


@dataclass
class TrainResult:
    out_dir: Path
    steps: int
    best_step: int
    best_val_loss: float
    elapsed_s: float
    history: list[dict[str, float]]


class _Dist:
    """World size/rank from torchrun's environment; initialises the process group if > 1."""

    def __init__(self, device: str) -> None:
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        self.local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        self.active = self.world > 1
        if self.active:
            import torch.distributed as dist

            if not dist.is_initialized():
                backend = "nccl" if device.startswith("cuda") else "gloo"
                dist.init_process_group(backend=backend)

    @property
    def main(self) -> bool:
        return self.rank == 0

    def device(self, device: str) -> torch.device:
        if device.startswith("cuda") and self.active:
            return torch.device("cuda", self.local_rank)
        dev = torch.device(device)
        if dev.type == "cuda" and dev.index is None:
            dev = torch.device("cuda", torch.cuda.current_device())
        return dev

    def any_true(self, flag: bool, device: torch.device) -> bool:
        if not self.active:
            return flag
        import torch.distributed as dist

        t = torch.tensor([1.0 if flag else 0.0], device=device)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        return bool(t.item() > 0)

    def in_sync(self, model: torch.nn.Module, device: torch.device) -> bool:
        """True when every rank holds the same parameters (checksums compared)."""
        if not self.active:
            return True
        import torch.distributed as dist

        total = sum(p.detach().double().sum() for p in model.parameters())
        t = torch.stack([total, -total]).to(device)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)  # (max, -min)
        return bool(abs(float(t[0] + t[1])) <= 1e-9 * max(1.0, abs(float(t[0]))))

    def barrier(self) -> None:
        if self.active:
            import torch.distributed as dist

            dist.barrier()

    def close(self) -> None:
        if self.active:
            import torch.distributed as dist

            if dist.is_initialized():
                dist.destroy_process_group()


def make_optimizer(model: ACTPolicy, cfg: ACTConfig) -> torch.optim.AdamW:
    """AdamW with the backbone in its own parameter group (lr_backbone)."""
    backbone = {id(p) for p in model.backbone_parameters()}
    rest = [p for p in model.parameters() if id(p) not in backbone and p.requires_grad]
    groups: list[dict[str, Any]] = [{"params": rest, "lr": cfg.lr}]
    bb = [p for p in model.backbone_parameters() if p.requires_grad]
    if bb:
        groups.append({"params": bb, "lr": cfg.lr_backbone})
    fused = all(p.is_cuda for g in groups for p in g["params"])  # one kernel for all tensors
    return torch.optim.AdamW(groups, lr=cfg.lr, weight_decay=cfg.weight_decay, fused=fused)


@torch.no_grad()
def validation_loss(
    model: ACTPolicy, data: ChunkDataset, max_samples: int, batch_size: int, amp: str
) -> dict[str, float]:
    """Mean losses over (up to max_samples evenly spaced) validation samples, eval mode."""
    was_training = model.training
    model.eval()
    n = len(data)
    idx = np.linspace(0, n - 1, min(n, max_samples)).round().astype(np.int64)
    idx = torch.as_tensor(np.unique(idx), device=data.frame_idx.device)
    sums = {"loss": 0.0, "l1": 0.0, "kl": 0.0}
    for start in range(0, len(idx), batch_size):
        chunk = idx[start : start + batch_size]
        with _autocast(amp, data.frame_idx.device):
            out = model(data.gather(chunk))
        for k in sums:
            sums[k] += float(out[k]) * len(chunk)
    model.train(was_training)
    return {k: v / len(idx) for k, v in sums.items()}


def _autocast(amp: str, device: torch.device):
    if amp == "bf16" and device.type == "cuda":
        return torch.autocast(device_type="cuda", dtype=torch.bfloat16)
    if amp not in ("none", "bf16"):
        raise ValueError(f"amp must be 'none' or 'bf16', got {amp!r}")
    import contextlib

    return contextlib.nullcontext()


def _read_curves(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def _write_curves(out_dir: Path, history: list[dict[str, float]]) -> None:
    from core.data.atomic import atomic_write_bytes, atomic_write_text

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CURVE_FIELDS, lineterminator="\n")
    writer.writeheader()
    for row in history:
        writer.writerow({k: row.get(k, float("nan")) for k in CURVE_FIELDS})
    atomic_write_text(out_dir / "curves.csv", buf.getvalue())

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["step"] for r in history]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for ax, key, title in ((axes[0], "loss", "loss (L1 + kl_weight KL)"), (axes[1], "l1", "L1")):
        ax.plot(steps, [r[f"train_{key}"] for r in history], label="train")
        ax.plot(steps, [r[f"val_{key}"] for r in history], label="val")
        ax.set_xlabel("step")
        ax.set_title(title)
        ax.set_yscale("log")
        ax.legend()
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(out_dir / "curves.png", png.getvalue())


def train(
    config: ACTConfig,
    train_demos: Sequence[DemoArrays],
    val_demos: Sequence[DemoArrays],
    out_dir: str | Path,
    opts: TrainOptions,
) -> TrainResult:
    """Train an ACT policy on in-memory demos; see the module docstring for the files written."""
    trainer = _Trainer(config, Path(out_dir), opts)
    trainer.setup(train_demos, val_demos)
    trainer.run()
    return trainer.finish(len(train_demos), len(val_demos))


class _Trainer:
    """One training run: set up (or resume) the model, optimise, validate and checkpoint."""

    def __init__(self, config: ACTConfig, out: Path, opts: TrainOptions) -> None:
        self.config, self.out, self.opts = config, out, opts
        self.dist = _Dist(opts.device)
        self.device = self.dist.device(opts.device)
        self.step, self.best_val, self.best_step, self.elapsed0 = 0, math.inf, -1, 0.0
        self.history: list[dict[str, float]] = []
        self.elapsed = 0.0
        self._resume_noise: torch.Tensor | None = None

    def setup(self, train_demos: Sequence[DemoArrays], val_demos: Sequence[DemoArrays]) -> None:
        """Seeds, the model (normalised on the train demos), optimiser, data on the device."""
        device, opts, out = self.device, self.opts, self.out
        if device.type == "cuda":
            torch.cuda.set_device(device)
            torch.backends.cuda.matmul.allow_tf32 = True
            torch.backends.cudnn.allow_tf32 = True
        torch.manual_seed(opts.seed)
        np.random.seed(opts.seed)
        resuming = opts.resume and (out / "last.safetensors").is_file()
        if resuming:
            saved = ACTConfig.load(out / "config.json")
            diff = self.config.diff(saved)
            if diff:
                raise CheckpointMismatchError(
                    f"{out / 'config.json'}: cannot resume, config differs {diff}"
                )
            self.config = saved
        config = self.config
        self.model = model = ACTPolicy(config)
        stats = training_stats(
            train_demos,
            config.min_std,
            config.variant == "particles",
            depth_cameras=config.cameras if config.uses_depth else (),
            depth_max_m=config.depth_max_m,
        )
        model.normalizer.set_stats(stats)
        if opts.backbone_weights and config.uses_images and not resuming:
            model.obs_encoder.load_backbone_weights(opts.backbone_weights)
        model.to(device)
        self.optimizer = make_optimizer(model, config)
        # sample indices on the device: no host<->device traffic or sync in the step loop
        self.gen = torch.Generator(device=device).manual_seed(opts.seed * 1000 + self.dist.rank)
        if resuming:
            self._resume()
        elif self.dist.main:
            out.mkdir(parents=True, exist_ok=True)
            config.save(out / "config.json")
            atomic_write_json(out / "stats.json", model.normalizer.stats_dict())
        k, variant, cams = config.chunk_size, config.variant, config.cameras
        self.train_data = ChunkDataset(train_demos, k, variant, cams, device)
        self.val_data = ChunkDataset(val_demos, k, variant, cams, device)
        self.net: torch.nn.Module = model
        if self.dist.active:
            from torch.nn.parallel import DistributedDataParallel

            self.net = DistributedDataParallel(
                model, device_ids=[device.index] if device.type == "cuda" else None
            )
        model.train()
        if self._resume_noise is not None:  # dropout and latent noise as the unbroken run drew
            self._set_noise_state(self._resume_noise.to(torch.uint8))

    def _resume(self) -> None:
        out = self.out
        load_weights(out / "last.safetensors", self.model, self.config)
        extra, extra_t = load_optimizer(out / "optimizer.safetensors", self.optimizer)
        self.step = int(extra["step"])
        self.best_val, self.best_step = float(extra["best_val"]), int(extra["best_step"])
        self.elapsed0 = float(extra.get("elapsed_s", 0.0))
        self.history = [r for r in _read_curves(out / "curves.csv") if r["step"] <= self.step]
        if f"rng_{self.dist.rank}" in extra_t:
            self.gen.set_state(extra_t[f"rng_{self.dist.rank}"].to(torch.uint8))
        self._resume_noise = extra_t.get(f"torch_rng_{self.dist.rank}")

    def _noise_state(self) -> torch.Tensor:
        """Torch's generator state on the device (dropout and the CVAE's latent noise draw it)."""
        if self.device.type == "cuda":
            return torch.cuda.get_rng_state(self.device)
        return torch.get_rng_state()

    def _set_noise_state(self, state: torch.Tensor) -> None:
        if self.device.type == "cuda":
            torch.cuda.set_rng_state(state, self.device)
        else:
            torch.set_rng_state(state)

    def run(self) -> None:
        """Optimise until `opts.steps` (or the time limit), validating every `eval_every`."""
        opts, device, model = self.opts, self.device, self.model
        pbar = None
        if opts.progress and self.dist.main:
            from tqdm import tqdm

            pbar = tqdm(total=opts.steps, initial=self.step, desc=f"train {self.config.variant}")
        t0 = time.perf_counter()
        zero = torch.zeros((), device=device)
        running = {"loss": zero.clone(), "l1": zero.clone(), "kl": zero.clone()}
        n_running = 0
        while self.step < opts.steps:
            idx = torch.randint(
                0, len(self.train_data), (opts.batch_size,), generator=self.gen, device=device
            )
            batch = self.train_data.gather(idx)
            with _autocast(opts.amp, device):
                losses = self.net(batch)
            self.optimizer.zero_grad(set_to_none=True)
            losses["loss"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), self.config.grad_clip_norm)
            self.optimizer.step()
            self.step += 1
            for k in running:
                running[k] += losses[k].detach().float()  # summed on the device: no sync per step
            n_running += 1
            elapsed = self.elapsed0 + time.perf_counter() - t0
            out_of_time = opts.time_limit_s is not None and elapsed >= opts.time_limit_s
            out_of_time |= opts.deadline_unix is not None and time.time() >= opts.deadline_unix
            out_of_time = self.dist.any_true(out_of_time, device)
            if pbar is not None:
                pbar.update(1)
            if self.step % opts.eval_every == 0 or self.step >= opts.steps or out_of_time:
                self._validate(elapsed, running, n_running, pbar)
                running = {k: zero.clone() for k in running}
                n_running = 0
            if out_of_time or self._stalled():
                break
        if pbar is not None:
            pbar.close()
        self.elapsed = self.elapsed0 + time.perf_counter() - t0

    def _stalled(self) -> bool:
        """True once `patience` validations in a row did not improve the best val loss."""
        p = self.opts.patience
        if p is None or not self.history:
            return False
        since_best = sum(1 for r in self.history if r["step"] > self.best_step)
        return since_best >= p

    def _validate(
        self, elapsed: float, running: dict[str, torch.Tensor], n_running: int, pbar: Any
    ) -> None:
        """Validation loss now: a curves row, the best weights, a checkpoint to resume from."""
        opts = self.opts
        val = validation_loss(
            self.model, self.val_data, opts.max_val_samples, opts.val_batch_size, opts.amp
        )
        row = {"step": float(self.step), "elapsed_s": elapsed}
        row.update({f"train_{k}": float(v) / max(n_running, 1) for k, v in running.items()})
        row.update({f"val_{k}": v for k, v in val.items()})
        self.history.append(row)
        if pbar is not None:
            pbar.set_postfix(train=f"{row['train_loss']:.4f}", val=f"{val['loss']:.4f}")
        if val["loss"] < self.best_val:
            self.best_val, self.best_step = val["loss"], self.step
            if self.dist.main:
                save_weights(self.out / "model.safetensors", self.model, self.config)
        if self.dist.main:
            self._checkpoint(elapsed)
        self.dist.barrier()

    def _checkpoint(self, elapsed: float) -> None:
        out = self.out
        save_weights(out / "last.safetensors", self.model, self.config)
        rng = {
            f"rng_{self.dist.rank}": self.gen.get_state(),
            f"torch_rng_{self.dist.rank}": self._noise_state(),
        }
        state = {
            "step": self.step,
            "best_val": self.best_val,
            "best_step": self.best_step,
            "elapsed_s": elapsed,
        }
        save_optimizer(
            out / "optimizer.safetensors", self.optimizer, {"json": state, "tensors": rng}
        )
        _write_curves(out, self.history)

    def finish(self, n_train_demos: int, n_val_demos: int) -> TrainResult:
        """train.json (rank 0), then the process group is closed."""
        device, model = self.device, self.model
        ranks_in_sync = self.dist.in_sync(model, device)
        if self.dist.main:
            summary = {
                "ranks_in_sync": ranks_in_sync,
                "variant": self.config.variant,
                "steps": self.step,
                "best_step": self.best_step,
                "best_val_loss": self.best_val,
                "elapsed_s": self.elapsed,
                "device": str(device),
                "device_name": torch.cuda.get_device_name(device)
                if device.type == "cuda"
                else "cpu",
                "world_size": self.dist.world,
                "n_train_samples": len(self.train_data),
                "n_val_samples": len(self.val_data),
                "n_train_demos": n_train_demos,
                "n_val_demos": n_val_demos,
                "n_parameters": sum(p.numel() for p in model.parameters()),
                "options": asdict(self.opts),
            }
            atomic_write_json(self.out / "train.json", summary)
        self.dist.barrier()
        self.dist.close()
        return TrainResult(
            self.out, self.step, self.best_step, self.best_val, self.elapsed, self.history
        )


def train_from_source(
    source: str | Path,
    config: ACTConfig,
    out_dir: str | Path,
    opts: TrainOptions,
    train_split: str = "train",
    val_split: str = "val",
) -> TrainResult:
    """Load the train/val demos from a dataset folder or NPZ, then `train`."""
    kw = dict(observation_kwargs(config), progress=opts.progress)
    train_demos = load_split(source, [train_split], **kw)
    val_demos = load_split(source, [val_split], **kw)
    result = train(config, train_demos, val_demos, out_dir, opts)
    if opts.series and int(os.environ.get("RANK", "0")) == 0:
        from core.policy.series_store import store_run_series

        store_run_series(out_dir, source, device=opts.device, progress=opts.progress)
    return result


def parse_args(argv: Sequence[str] | None = None) -> tuple[str, str, ACTConfig, TrainOptions]:
    """(source, out, config, options) from `python -m core.policy.train`'s command line."""
    import argparse

    d, c = TrainOptions(), ACTConfig()  # the defaults' one source
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("source", help="dataset folder or NPZ written by core.policy.dataset.save_npz")
    ap.add_argument("--out", required=True, help="run folder to write (or resume)")
    ap.add_argument("--variant", default=c.variant, choices=VARIANTS)
    ap.add_argument("--steps", type=int, default=d.steps, help="optimiser steps in total")
    ap.add_argument("--batch-size", type=int, default=d.batch_size, help="samples per step")
    ap.add_argument("--device", default=d.device, help="cpu | cuda | cuda:N")
    ap.add_argument("--seed", type=int, default=d.seed)
    ap.add_argument("--eval-every", type=int, default=d.eval_every, help="validate every N steps")
    ap.add_argument("--time-limit", type=float, default=d.time_limit_s, help="seconds")
    ap.add_argument(
        "--deadline", type=float, default=d.deadline_unix, help="stop at this time.time()"
    )
    ap.add_argument(
        "--patience",
        type=int,
        default=d.patience,
        help="stop after N validations without a better validation loss",
    )
    ap.add_argument("--amp", default=d.amp, choices=AMP_MODES)
    ap.add_argument("--backbone-weights", default=d.backbone_weights)
    ap.add_argument("--resume", action="store_true", default=d.resume)
    ap.add_argument("--tiny", action="store_true")
    ap.add_argument("--image-size", default=None, help="HxW for vision/rgbd, e.g. 240x320")
    ap.add_argument("--lr", type=float, default=None, help=f"learning rate (default {c.lr:g})")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument(
        "--no-series", action="store_true", help="do not store the chunk series of every demo"
    )
    a = ap.parse_args(argv)
    config = build_config(a.variant, a.tiny, a.image_size, a.backbone_weights, a.lr)
    opts = TrainOptions(
        steps=a.steps,
        batch_size=a.batch_size,
        device=a.device,
        seed=a.seed,
        eval_every=a.eval_every,
        time_limit_s=a.time_limit,
        deadline_unix=a.deadline,
        patience=a.patience,
        amp=a.amp,
        backbone_weights=a.backbone_weights,
        resume=a.resume,
        progress=not a.no_progress,
        series=not a.no_series,
    )
    return a.source, a.out, config, opts


def main(argv: Sequence[str] | None = None) -> None:
    """`python -m core.policy.train` (for torchrun and machines without the ropetwin CLI)."""
    source, out, config, opts = parse_args(argv)
    res = train_from_source(source, config, out, opts)
    if int(os.environ.get("RANK", "0")) == 0:
        print(
            f"trained {res.steps} steps; best val loss {res.best_val_loss:.5f} at {res.best_step}"
        )


def build_config(
    variant: str,
    tiny: bool,
    image_size: str | None,
    backbone_weights: str | None,
    lr: float | None = None,
) -> ACTConfig:
    """The config the CLI trains: defaults (or `tiny`), image size and BN mode for vision."""
    kw: dict[str, Any] = {"variant": variant}
    if image_size:
        try:
            h, w = (int(x) for x in image_size.lower().split("x"))
        except ValueError:
            raise ValueError(f"--image-size must look like 240x320, got {image_size!r}") from None
        kw["image_height"], kw["image_width"] = h, w
    kw["frozen_backbone_bn"] = bool(backbone_weights)
    if lr is not None:
        kw["lr"] = kw["lr_backbone"] = lr
    return ACTConfig.tiny(**kw) if tiny else ACTConfig(**kw)


if __name__ == "__main__":
    main()
