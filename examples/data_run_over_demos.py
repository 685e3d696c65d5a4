"""Run a stage over every demo through Ray (local mode, or --address to join a cluster).

    .venv/bin/python examples/data_run_over_demos.py DATASET [--workers 2] [--address auto]

Try it on the dataset made by examples/data_export.py (/tmp/ropetwin_export/dataset).
"""

from __future__ import annotations

import argparse

import numpy as np

from core.data.driver import run_over_demos, summarize


def path_length(demo) -> float:
    """A toy stage: how far the left gripper travels in the demo (metres)."""
    p = demo.poses()[:, :3]
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--address", default=None, help="Ray cluster address (default: local)")
    args = ap.parse_args()
    out = run_over_demos(args.dataset, path_length, workers=args.workers, address=args.address)
    for demo_id, o in out.items():
        print(f"{demo_id}: {o.result:.3f} m" if o.ok else f"{demo_id}: FAILED {o.error}")
    print(summarize(out))


if __name__ == "__main__":
    main()
