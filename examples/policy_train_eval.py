"""Train a tiny particle ACT policy on CPU and evaluate it the paper's way.

    .venv/bin/python examples/policy_train_eval.py [DATASET] [--steps 300]

DATASET is a processed dataset (default sessions/sample: `ropetwin synth` + `ropetwin process`).
The run goes to DATASET/runs/example_tiny_particles (config, weights, curves.png, metrics.json).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from core.policy.evaluate import evaluate_run
from core.policy.train import TrainOptions, build_config, train_from_source


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset", nargs="?", default="sessions/sample")
    ap.add_argument("--steps", type=int, default=300)
    a = ap.parse_args()
    run = Path(a.dataset) / "runs" / "example_tiny_particles"
    config = build_config("particles", tiny=True, image_size=None, backbone_weights=None)
    res = train_from_source(
        a.dataset, config, run, TrainOptions(steps=a.steps, batch_size=16, eval_every=100)
    )
    print(f"trained {res.steps} steps, best val loss {res.best_val_loss:.4f} at {res.best_step}")
    split = "test"
    m = evaluate_run(run, a.dataset, split=split, n_iters=50)
    l1 = m["l1_end_of_chunk_1e-3"]
    print(f"{split}: L1 at the end of the k=20 chunk {l1['mean']:.2f} ± {l1['std']:.2f} (1e-3)")
    print(f"curves: {run / 'curves.png'}; metrics: {run / 'metrics.json'}")


if __name__ == "__main__":
    main()
