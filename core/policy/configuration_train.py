"""`TrainOptions`: how long and where to train an ACT policy (the model is `ACTConfig`'s).

The one source of the training defaults: `ropetwin train` (app/cli/policy.py) and
`python -m core.policy.train` read theirs from this dataclass. No torch import, so the CLI can
build its options at start-up.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TrainOptions:
    """How long and where to train (not part of the model config)."""

    steps: int = 2000
    batch_size: int = 8
    device: str = "cpu"
    seed: int = 0
    eval_every: int = 200
    max_val_samples: int = 4096
    val_batch_size: int = 256
    time_limit_s: float | None = None
    deadline_unix: float | None = None  # stop at this wall-clock time (time.time()), e.g. a batch
    patience: int | None = None  # stop after this many validations without a better val loss
    amp: str = "none"  # "none" | "bf16" (CUDA autocast)
    backbone_weights: str | None = None
    resume: bool = False
    progress: bool = True
    series: bool = (
        True  # then store the run's chunk series for every demo (core.policy.series_store)
    )


AMP_MODES = ("none", "bf16")
