"""Predict an action chunk for one frame of a demo and plot it against the human's trajectory.

    .venv/bin/python examples/policy_predict_chunk.py RUN DATASET DEMO_ID [--frame 0]

Writes policy_chunk.png: gripper x, y, z of both arms, teleop (line) and predicted chunk (dots).
"""

from __future__ import annotations

import argparse

import numpy as np

from core.data.store import Dataset
from core.policy.run import load_run, predict_chunk


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("dataset")
    ap.add_argument("demo")
    ap.add_argument("--frame", type=int, default=0)
    ap.add_argument("--out", default="policy_chunk.png")
    a = ap.parse_args()
    run = load_run(a.run)
    demo = Dataset.open(a.dataset).demo(a.demo)
    chunk = predict_chunk(run, demo, a.frame)
    poses = demo.poses()
    k = len(chunk)
    gt = np.concatenate([poses[1:], poses[-1:]])[a.frame : a.frame + k]
    err = np.abs(chunk[: len(gt)] - gt).mean(axis=1)
    print(f"L1 per step (1e-3): {np.round(err * 1e3, 2).tolist()}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(11, 5), sharex=True)
    t = np.arange(len(poses))
    steps = a.frame + 1 + np.arange(k)
    for arm, name in ((0, "left"), (1, "right")):
        for j, axis in enumerate("xyz"):
            ax = axes[arm, j]
            ax.plot(t, poses[:, 8 * arm + j], label="teleop")
            ax.plot(steps, chunk[:, 8 * arm + j], ".", label="policy chunk")
            ax.set_title(f"{name} {axis} [m]")
    axes[0, 0].legend()
    fig.tight_layout()
    fig.savefig(a.out, dpi=100)
    print(f"written {a.out}")


if __name__ == "__main__":
    main()
