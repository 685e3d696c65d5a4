"""How long a re-seeded twin should settle: re-grounding error vs the settle time (issue 13).

On one rope's held-out demos (sessions/paper_fidelity), the twin with the fitted parameters of
a sysid_bench report is re-seeded at each later snapshot from the world rope (oracle) and from
the rope perceived there, then left to settle `s` seconds with the grippers still before the
frame is recorded. Prints and writes the twin's mean distance to the world rope at that frame.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/reground_settle_bench.py \\
        --dataset sessions/paper_fidelity --report benchmarks/results/sysid_rope_a_truth.json \\
        --json benchmarks/results/reground_settle_rope_a.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from bench_machine import describe

SETTLES = (0.0, 1 / 30, 0.1, 0.2)


def _error_at(res, truth: np.ndarray, frames: list[int]) -> dict[int, float]:
    """Twin vs world rope (resampled to the twin's points, direction chosen at frame 0)."""
    from core.fidelity.drift import truth_drift

    mean = truth_drift(truth, res.particles)["mean_m"]
    return {f: float(mean[f]) for f in frames}


def run(dataset: Path, report: dict) -> dict:
    from core.data.rope_params import RopeParams
    from core.data.store import Dataset
    from core.fidelity.rope_fit import reground_seeds
    from core.fidelity.sysid import FitDemo
    from core.sim.playback import batch_playback

    ds = Dataset.open(dataset)
    fitted = RopeParams.from_dict(report["params_after"])
    rows = []
    for demo_id in report["held_out_demos"]:
        d = FitDemo.of(ds.demo(demo_id))
        if report["start"] == "truth":
            d.start = ds.demo(demo_id).ground_truth("particles100").astype(np.float64)
        frames = [o.frame for o in d.obs.snapshots if o.frame < len(d.poses)]
        sources = {"world rope": {f: d.obs.truth[f] for f in frames}}
        perceived = reground_seeds(d, fitted.length)
        if perceived:
            sources["perceived rope"] = perceived
        for source, seeds in sources.items():
            for s in SETTLES:
                t0 = time.process_time()
                res = batch_playback(
                    [d.start],
                    [d.poses],
                    [fitted],
                    reground=[seeds],
                    reground_settle=s,
                    device="cpu",
                )[0]
                err = _error_at(res, d.obs.truth, sorted(seeds))
                rows.append(
                    {
                        "demo": demo_id,
                        "source": source,
                        "settle_s": s,
                        "error_mm": {str(f): e * 1e3 for f, e in err.items()},
                        "cpu_s": time.process_time() - t0,
                    }
                )
                print(
                    f"{demo_id} {source:14s} settle {s:.3f} s: "
                    + ", ".join(f"f{f} {e * 1e3:.1f} mm" for f, e in err.items()),
                    flush=True,
                )
    return {
        "rows": rows,
        "report": report.get("rope_id"),
        "start": report["start"],
        "machine": f"{describe()}, load {os.getloadavg()[0]:.1f}",
        "sim_commit": os.popen("git rev-parse --short HEAD").read().strip(),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--dataset", type=Path, required=True, help="a processed paper-preset dataset")
    p.add_argument("--report", type=Path, required=True, help="a sysid_bench JSON (fitted params)")
    p.add_argument("--json", type=Path, help="write the rows here")
    args = p.parse_args()
    report = json.loads(args.report.read_text())
    out = run(args.dataset, next(iter(report.values())) if len(report) == 1 else report)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
