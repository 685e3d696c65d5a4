"""Execute a particle policy in core.sim from a demo's initial rope and count crossings.

    .venv/bin/python examples/policy_rollout.py RUN DATASET DEMO_ID [--closed-loop --steps 60]

Open loop (default): the chunk predicted from the initial state is played back, as in the
paper's Figure 1. Closed loop: the policy sees the simulated rope every frame (temporal
ensembling). Crossings: top-down count on the particle chain (core.policy.rollout).
"""

from __future__ import annotations

import argparse

from core.data.store import Dataset
from core.policy.rollout import rollout
from core.policy.run import load_run


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("dataset")
    ap.add_argument("demo")
    ap.add_argument("--closed-loop", action="store_true")
    ap.add_argument("--steps", type=int, default=None)
    a = ap.parse_args()
    res = rollout(load_run(a.run), Dataset.open(a.dataset).demo(a.demo), a.closed_loop, a.steps)
    for key, value in res.summary().items():
        print(f"{key}: {value}")


if __name__ == "__main__":
    main()
