"""A fit's parameters played from the other start: how much of the drift is the start's.

`sysid_bench.py` fits from perceived starts or from the true ones and scores from the same. This
plays the held-out demos of one of its reports with that report's fitted parameters from the
start named here, so the two effects part: a true-start fit scored from the perceived starts
shows what perceiving the start costs whatever the parameters (docs/benchmarks.md, session 11).

    PYTHONPATH=$PWD .venv/bin/python benchmarks/sysid_cross_bench.py \\
        --dataset sessions/fid4_solver --start perceived \\
        --report benchmarks/results/sysid_rope_a_fid4_solver_r2_truth.json \\
        --json benchmarks/results/sysid_cross_fid4_solver_truthfit_perceived.json
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np
from bench_machine import describe
from sysid_bench import fit_demos


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dataset", type=Path, required=True, help="the dataset the report fitted")
    ap.add_argument("--report", type=Path, required=True, help="a sysid_bench.py JSON")
    ap.add_argument("--start", choices=["perceived", "truth"], required=True, help="play from")
    ap.add_argument("--json", type=Path, help="write the per-demo drift here")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    import warp as wp

    wp.config.quiet = True
    from core.data.store import Dataset
    from core.fidelity.rope_fit import demo_scores, play_each

    ds = Dataset.open(args.dataset)
    (rep,) = json.loads(args.report.read_text()).values()
    demos = fit_demos(ds, rep["held_out_demos"], args.start)
    fitted = {k: rep["params_after"][k] for k in rep["trace"]["keys"]}
    params = ds.rope_params(rep["rope_id"], 0).with_(**fitted)
    rows = {
        d.demo_id: None if r is None else demo_scores(d, r, rep["config"]["frame_step"])
        for d, r in zip(demos, play_each(demos, params, "cpu"), strict=True)
    }
    first = [r["first_macro_truth_m"] for r in rows.values() if r is not None]
    mean = 1e3 * float(np.mean(first))
    print(
        f"{args.report.name} (fitted from {rep['start']} starts) played from {args.start}: "
        f"first-macro drift {mean:.1f} mm mean over {len(first)} held-out demos"
    )
    if args.json:
        out = {
            "machine": describe(),
            "report": str(args.report),
            "fitted_from": rep["start"],
            "played_from": args.start,
            "params": fitted,
            "first_macro_truth_mm": {
                i: None if r is None else 1e3 * r["first_macro_truth_m"] for i, r in rows.items()
            },
            "mean_first_macro_truth_mm": mean,
        }
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
