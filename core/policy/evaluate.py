"""The paper's evaluation: L1 at the end of the k-step chunk, inference time and peak memory.

Metric (as the paper): for each test demo, predict the chunk from its initial state (t = 0) and
take the L1 (mean absolute difference over the 16 bimanual pose values, raw units: metres,
quaternion components, openness) between the predicted and ground-truth action at the chunk's
last step; mean +- std over demos, reported in 1e-3. Also: the per-step L1 curve along the
chunk, the same end-of-chunk metric from every timestep whose chunk is not padded, and a
position-only variant in millimetres.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from core.policy.dataset import DemoArrays, all_chunk_indices, chunk_indices
from core.policy.modeling_act import ACTPolicy

POSITION_DIMS = (0, 1, 2, 8, 9, 10)


def chunk_l1(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Per-step L1 over the last axis: (..., k, D) -> (..., k)."""
    return np.abs(np.asarray(pred, np.float64) - np.asarray(gt, np.float64)).mean(axis=-1)


def _inputs(cfg, demos: Sequence[DemoArrays], which: list[tuple[int, int]], device):
    proprio = np.stack([demos[i].poses[t] for i, t in which])
    out = {"proprio": torch.as_tensor(proprio, dtype=torch.float32, device=device)}
    if cfg.variant == "particles":
        parts = np.stack([demos[i].particles[t] for i, t in which])
        out["particles"] = torch.as_tensor(parts, dtype=torch.float32, device=device)
    else:
        imgs = np.stack([np.stack([demos[i].frames[c][t] for c in cfg.cameras]) for i, t in which])
        out["images"] = torch.as_tensor(imgs, device=device)
    if cfg.uses_depth:
        depth = np.stack([np.stack([demos[i].depth[c][t] for c in cfg.cameras]) for i, t in which])
        out["depth"] = torch.as_tensor(depth.astype(np.float32), device=device)
    return out


@torch.no_grad()
def predict_many(
    policy: ACTPolicy,
    demos: Sequence[DemoArrays],
    which: list[tuple[int, int]],
    device: torch.device,
    batch_size: int = 128,
) -> np.ndarray:
    """Chunks (len(which), k, D) for (demo index, frame) pairs."""
    policy.eval()
    out = []
    for s in range(0, len(which), batch_size):
        inp = _inputs(policy.config, demos, which[s : s + batch_size], device)
        out.append(policy.predict(**inp).float().cpu().numpy())
    return np.concatenate(out, axis=0)


def _mean_std(x: np.ndarray, scale: float = 1.0) -> dict[str, float]:
    x = np.asarray(x, np.float64) * scale
    return {"mean": float(x.mean()), "std": float(x.std()), "n": int(x.size)}


def accuracy_metrics(
    policy: ACTPolicy, demos: Sequence[DemoArrays], device: torch.device, all_timesteps: bool = True
) -> dict[str, Any]:
    """End-of-chunk L1 from the initial state, per-step curve, and the same from every t."""
    k = policy.config.chunk_size
    gts, pads = [], []
    for d in demos:
        idx, pad = chunk_indices(d.n_frames, 0, k)
        gts.append(d.actions()[idx])
        pads.append(pad)
    pred0 = predict_many(policy, demos, [(i, 0) for i in range(len(demos))], device)
    gt0 = np.stack(gts)
    if np.stack(pads).any():
        short = [d.demo_id for d, p in zip(demos, pads, strict=True) if p.any()]
        raise ValueError(f"demos shorter than the chunk ({k + 1} frames): {short}")
    per_step0 = chunk_l1(pred0, gt0)  # (n_demos, k)
    pos0 = np.abs(pred0[:, -1, POSITION_DIMS] - gt0[:, -1, POSITION_DIMS]).mean(axis=-1)
    metrics: dict[str, Any] = {
        "n_demos": len(demos),
        "demo_ids": [d.demo_id for d in demos],
        "l1_end_of_chunk_1e-3": _mean_std(per_step0[:, -1], 1e3),
        "l1_end_of_chunk_per_demo_1e-3": (per_step0[:, -1] * 1e3).tolist(),
        "position_l1_end_of_chunk_mm": _mean_std(pos0, 1e3),
        "l1_per_step_1e-3": (per_step0.mean(axis=0) * 1e3).tolist(),
        "l1_per_step_per_demo_1e-3": (per_step0 * 1e3).tolist(),
    }
    if all_timesteps:
        which = [(i, t) for i, d in enumerate(demos) for t in range(d.n_frames - k + 1)]
        pred = predict_many(policy, demos, which, device)
        # each demo's actions built once, all its unpadded chunks gathered in one indexing
        gt = np.concatenate(
            [d.actions()[all_chunk_indices(d.n_frames, k)[0][: d.n_frames - k + 1]] for d in demos]
        )
        per_step = chunk_l1(pred, gt)
        per_t_end = per_step[:, -1]
        by_t: dict[int, list[float]] = {}
        for (_, t), v in zip(which, per_t_end, strict=True):
            by_t.setdefault(t, []).append(float(v))
        metrics["all_timesteps"] = {
            "n_samples": len(which),
            "l1_end_of_chunk_1e-3": _mean_std(per_t_end, 1e3),
            "l1_per_step_1e-3": (per_step.mean(axis=0) * 1e3).tolist(),
            "l1_end_of_chunk_by_t_1e-3": [float(np.mean(by_t[t]) * 1e3) for t in sorted(by_t)],
        }
    return metrics


@dataclass
class TimingResult:
    mode: str
    dtype: str
    mean_ms: float
    std_ms: float
    median_ms: float
    n_iters: int
    peak_mb: float | None
    device: str

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def time_inference(
    build_policy,
    example: dict[str, torch.Tensor],
    device: torch.device,
    mode: str = "graph",
    dtype: torch.dtype = torch.float32,
    n_warmup: int = 20,
    n_iters: int = 200,
) -> TimingResult:
    """Per-step latency at the example's batch size, synchronised after every step.

    `build_policy()` returns a CPU policy; it is moved to `device` inside the measurement so
    the peak (torch.cuda.max_memory_allocated) covers weights, buffers and the graph pool.
    mode: "eager" | "graph" (one captured CUDA graph) | "compile" (torch.compile
    reduce-overhead). GPU times come from CUDA events; CPU from perf_counter.
    """
    cuda = device.type == "cuda"
    if cuda:
        import gc

        gc.collect()  # free earlier models now, not in the middle of this measurement
        torch.cuda.synchronize(device)
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats(device)
        base = torch.cuda.memory_allocated(device)
    policy = build_policy().drop_vae_encoder().eval()
    if dtype != torch.float32:
        policy.to_inference_dtype(dtype)
    policy.to(device)
    example = {k: v.to(device) for k, v in example.items()}
    if mode == "graph":
        if not cuda:
            raise ValueError("mode 'graph' needs a CUDA device")
        step = _graph_step(policy, example)
    elif mode == "compile":
        compiled = torch.compile(policy.predict, mode="reduce-overhead", fullgraph=True)

        def step():
            return compiled(**example)
    elif mode == "eager":

        def step():
            return policy.predict(**example)
    else:
        raise ValueError(f"mode must be eager, graph or compile, got {mode!r}")
    times = []
    with torch.no_grad():
        for _ in range(n_warmup):
            step()
        if cuda:
            torch.cuda.synchronize(device)
            starts = [torch.cuda.Event(enable_timing=True) for _ in range(n_iters)]
            ends = [torch.cuda.Event(enable_timing=True) for _ in range(n_iters)]
            for i in range(n_iters):
                starts[i].record()
                step()
                ends[i].record()
                ends[i].synchronize()
            times = [s.elapsed_time(e) for s, e in zip(starts, ends, strict=True)]
        else:
            for _ in range(n_iters):
                t0 = time.perf_counter()
                step()
                times.append((time.perf_counter() - t0) * 1e3)
    peak = None
    if cuda:
        peak = (torch.cuda.max_memory_allocated(device) - base) / 2**20
    arr = np.asarray(times)
    name = torch.cuda.get_device_name(device) if cuda else "cpu"
    res = TimingResult(
        mode,
        str(dtype).replace("torch.", ""),
        float(arr.mean()),
        float(arr.std()),
        float(np.median(arr)),
        n_iters,
        peak,
        name,
    )
    return res


def _graph_step(policy: ACTPolicy, example: dict[str, torch.Tensor]):
    from core.policy.graph_runner import GraphedPredictor

    runner = GraphedPredictor(policy, example)

    def step():
        return runner(**example)

    step.runner = runner  # keep the graph alive with the closure
    return step


def evaluate_run(
    run_dir: str | Path,
    source: str | Path,
    split: str = "test",
    device: str = "cpu",
    timing_modes: Sequence[str] | None = None,
    n_iters: int = 200,
    all_timesteps: bool = True,
    write: bool = True,
    series: bool = True,
) -> dict[str, Any]:
    """Accuracy + timing of a run on a split; writes metrics.json into the run folder and (with
    `series`) stores the chunk series of every demo of `source` it does not hold yet."""
    from core.data.atomic import atomic_write_json
    from core.policy.dataset import load_split, observation_kwargs
    from core.policy.run import load_policy

    run = Path(run_dir)
    dev = torch.device(device)
    policy, cfg = load_policy(run, device="cpu")
    demos = load_split(source, [split], **observation_kwargs(cfg))
    policy.to(dev)
    metrics = accuracy_metrics(policy, demos, dev, all_timesteps=all_timesteps)
    metrics.update({"split": split, "variant": cfg.variant, "run": str(run)})
    example = _inputs(cfg, demos, [(0, 0)], "cpu")
    if timing_modes is None:
        timing_modes = ["eager", "graph"] if dev.type == "cuda" else ["eager"]
    del policy
    metrics["timing"] = [
        time_inference(
            lambda: load_policy(run, "cpu")[0], example, dev, m, n_iters=n_iters
        ).to_dict()
        for m in timing_modes
    ]
    if write:
        atomic_write_json(run / "metrics.json", metrics)
    if series:
        from core.policy.series_store import store_run_series

        store_run_series(run, source, device=device, progress=False)
    return metrics
