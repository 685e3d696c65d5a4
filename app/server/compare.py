"""Policy comparison for the inspector: chunks at every frame, L1 at the end of the chunk,
open-loop rollouts, and training the small sample policies when a dataset has none.

Everything model-related goes through core.policy's small API (`load_run`, `predict_chunk`,
`train_from_source`); the rollout through core.sim's `RopeSim`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.server.jobs import ProgressFn
from core.data.conventions import actions_from_poses


@dataclass
class ChunkSeries:
    """One run's predictions on one demo: chunks (T, k, 16), L1 at chunk end (T,), timings.

    While it is being computed, only frames [0, n_done) hold values (the rest are zeros):
    the Compare tab shows those at once instead of waiting for the whole demo.
    """

    run: str
    variant: str
    chunks: np.ndarray
    l1_end: np.ndarray
    infer_ms: np.ndarray
    n_done: int | None = None  # None: every frame is computed

    @property
    def done(self) -> int:
        """How many frames (from frame 0) are computed."""
        return len(self.chunks) if self.n_done is None else self.n_done

    @property
    def chunk_size(self) -> int:
        """k: the run's own chunk length (its ACTConfig.chunk_size)."""
        return int(self.chunks.shape[1])

    @property
    def complete(self) -> bool:
        return self.done == len(self.chunks)

    def chunk_at(self, t: int) -> np.ndarray | None:
        """The (k, 16) chunk predicted at frame t, or None while it is not computed yet."""
        t = min(t, len(self.chunks) - 1)
        return self.chunks[t] if 0 <= t < self.done else None

    def numbers(self) -> dict[str, float]:
        """The demo's numbers (so far): L1 at k from the initial state (x1e-3), inference ms."""
        d = max(self.done, 1)
        return {
            "l1_k_initial_e3": float(self.l1_end[0] * 1e3),
            "l1_k_mean_e3": float(np.mean(self.l1_end[:d]) * 1e3),
            "infer_ms_mean": float(np.mean(self.infer_ms[:d])),
            "infer_ms_std": float(np.std(self.infer_ms[:d])),
        }


def human_chunk(poses: np.ndarray, t: int, k: int) -> np.ndarray:
    """The human's (k, 16) chunk from frame t: actions[t : t+k] (core.data.conventions'
    action shift), padded with the last action past the end of the demo."""
    actions = actions_from_poses(poses)
    return actions[np.minimum(np.arange(t, t + k), len(actions) - 1)]


def l1_end_of_chunk(chunk: np.ndarray, poses: np.ndarray, t: int) -> float:
    """Mean absolute error over the 16 values between the chunk's last action and the human's
    (the last action of the human's chunk from t of the same length)."""
    target = human_chunk(poses, t, len(chunk))[-1]
    return float(np.mean(np.abs(np.asarray(chunk[-1], dtype=np.float64) - target)))


def compute_series(
    run_obj: Any,
    run_name: str,
    demo: Any,
    progress: ProgressFn | None = None,
    batch_size: int | None = None,
    on_partial: Callable[[ChunkSeries], None] | None = None,
    partial_every_s: float = 1.0,
) -> ChunkSeries:
    """The chunk at every frame of the demo (the policy sees that frame's observation),
    `batch_size` frames per forward pass; `ms` is each frame's share of its batch's time.
    `on_partial` gets the series so far after the first batch, then every `partial_every_s`.

    Default batch: 16 frames for particle policies (1.9x faster on CPU), 1 for vision ones
    (their ResNet on 640x480 images is no faster batched on CPU: benchmarks/chunk_series_bench.py).
    """
    from core.policy.run import predict_chunks

    if batch_size is None:
        batch_size = 16 if _variant(run_obj) == "particles" else 1
    poses = demo.poses()
    n = len(poses)
    variant = _variant(run_obj)
    predict_chunks(run_obj, demo, [0], batch_size=1)  # warm-up (first call builds caches)
    all_chunks: np.ndarray | None = None
    l1, ms = np.zeros(n), np.zeros(n)
    last_partial = -np.inf
    for b in range(0, n, batch_size):
        frames = list(range(b, min(n, b + batch_size)))
        t0 = time.perf_counter()
        got = np.asarray(predict_chunks(run_obj, demo, frames, batch_size), np.float64)
        ms[frames] = (time.perf_counter() - t0) * 1e3 / len(frames)
        if all_chunks is None:
            all_chunks = np.zeros((n, *got.shape[1:]))
        all_chunks[frames] = got
        for t in frames:
            l1[t] = l1_end_of_chunk(all_chunks[t], poses, t)
        done = frames[-1] + 1
        if progress is not None:
            progress(done / n, f"chunk {done}/{n}")
        now = time.monotonic()
        if on_partial is not None and done < n and now - last_partial >= partial_every_s:
            last_partial = now
            snap = (all_chunks.copy(), l1.copy(), ms.copy())
            on_partial(ChunkSeries(run_name, variant, *snap, n_done=done))
    if all_chunks is None:
        raise ValueError(f"{getattr(demo, 'path', demo)}: the demo has no frames")
    return ChunkSeries(run_name, variant, all_chunks, l1, ms)


def _variant(run_obj: Any) -> str:
    cfg = getattr(run_obj, "config", None)
    return str(getattr(cfg, "variant", getattr(run_obj, "variant", "?")))


def rollout(
    particles: np.ndarray,
    pose_now: np.ndarray,
    chunk: np.ndarray,
    params: Any,
    progress: ProgressFn | None = None,
) -> np.ndarray:
    """Execute a (k, 16) chunk open-loop in the sim from the rope at the current frame.

    Returns the rope (N, 3) after the last action: the ghost shown beside the human's rope.
    """
    from core.sim.playback import playback

    traj = np.concatenate([np.asarray(pose_now, np.float64)[None], np.asarray(chunk, np.float64)])

    def cb(done: int, total: int) -> None:
        if progress is not None:
            progress(done / max(total, 1), f"sim step {done}/{total}")

    res = playback(np.asarray(particles, np.float64), traj, params, settle_seconds=0.0, progress=cb)
    return np.asarray(res.particles[-1], dtype=np.float64)


SAMPLE_STEPS = {"particles": 300, "vision": 40}  # a few minutes on 2 CPU cores
PROGRESS_POLL_S = 1.0  # how often training progress is read from the run's curves.csv


def train_sample_policies(
    dataset_path: Any,
    steps: dict[str, int] | int | None = None,
    progress: ProgressFn | None = None,
) -> list[str]:
    """Train small CPU versions of both variants into <dataset>/runs/sample-<variant>.

    `steps` per variant (default SAMPLE_STEPS: the vision ResNet is far dearer per step).
    """
    import threading
    from pathlib import Path

    from core.pipeline import process_dataset
    from core.policy.train import TrainOptions, build_config, train_from_source

    todo = [
        m.parent.name
        for m in sorted((Path(dataset_path) / "demos").glob("*/meta.json"))
        if not (m.parent / "derived" / "playback.npz").exists()
    ]
    if todo:  # training reads every demo's simulated playback
        if progress is not None:
            progress(0.0, f"processing {len(todo)} demo(s) first (perception + playback)")
        process_dataset(dataset_path, demo_ids=todo, progress=False)
    out_names = []
    variants = ("particles", "vision")
    per_variant = dict(SAMPLE_STEPS)
    if isinstance(steps, int):
        per_variant = {v: steps for v in variants}
    elif steps:
        per_variant.update(steps)
    for vi, variant in enumerate(variants):
        n_steps = per_variant[variant]
        out = Path(dataset_path) / "runs" / f"sample-{variant}"
        cfg = build_config(variant, tiny=True, image_size=None, backbone_weights=None)
        opts = TrainOptions(
            steps=n_steps,
            device="cpu",
            eval_every=max(n_steps // 4, 1),
            max_val_samples=64,
            progress=False,
        )
        stop = threading.Event()

        def watch(
            vi: int = vi, out: Path = out, variant: str = variant, n: int = n_steps, stop=stop
        ) -> None:
            while not stop.wait(PROGRESS_POLL_S):
                step = _last_step(out / "curves.csv")
                if progress is not None:
                    frac = (vi + min(step / n, 1.0)) / len(variants)
                    progress(frac, f"{variant}: step {step}/{n}")

        th = threading.Thread(target=watch, daemon=True)
        th.start()
        try:
            train_from_source(dataset_path, cfg, out, opts)
        finally:
            stop.set()
        out_names.append(out.name)
    return out_names


def _last_step(csv_path: Any) -> int:
    try:
        lines = [ln for ln in open(csv_path, encoding="utf-8").read().splitlines() if ln.strip()]
    except OSError:
        return 0
    if len(lines) < 2:
        return 0
    try:
        return int(float(lines[-1].split(",")[0]))
    except ValueError:
        return 0
