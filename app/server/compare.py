"""Policy comparison for the inspector: chunks at every frame, L1 at the end of the chunk,
open-loop rollouts, and training the small sample policies when a dataset has none.

Everything model-related goes through core.policy's small API (`load_run`, the chunk series of
core.policy.series and its store, `train_from_source`); the rollout through core.sim's playback.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.server.jobs import ProgressFn
from core.policy.series import ChunkSeries, compute_series, human_chunk, l1_end_of_chunk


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


__all__ = [
    "ChunkSeries",
    "compute_series",
    "human_chunk",
    "l1_end_of_chunk",
    "rollout",
    "train_sample_policies",
]
