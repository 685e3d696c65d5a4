"""How close can any parameter set bring the twin to the world? A scan -> table (+ JSON).

Plays every demo of one rope from its true start (ground_truth/particles100: physics only)
with the nominal parameters, the world's true ones, and variants of either (parameters scaled,
or twin options such as `segments`, `substeps`, `iterations`), all in one CPU batch, and prints
the mean / median twin-vs-world distance at the end of the first macro action (issue 13's
measure), and whether the fit's objective (wrist pixels, later snapshots) moves with it per
demo. If no variant comes near the target, the gap is the model's, not the parameters'.

    python benchmarks/twin_floor_bench.py --dataset sessions/fid2_cal --rope rope_a \\
        --json benchmarks/results/twin_floor_fid2_cal.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_machine import describe  # noqa: E402

# name -> (base "nominal" | "true", parameter factors, twin options)
VARIANTS: dict[str, tuple[str, dict[str, float], dict]] = {
    "nominal": ("nominal", {}, {}),
    "true params": ("true", {}, {}),
    "true, EI x0.1": ("true", {"bend_stiffness": 0.1}, {}),
    "true, EI x0.3": ("true", {"bend_stiffness": 0.3}, {}),
    "true, EI x3": ("true", {"bend_stiffness": 3.0}, {}),
    "true, EI x10": ("true", {"bend_stiffness": 10.0}, {}),
    "true, friction x0.5": ("true", {"friction": 0.5}, {}),
    "true, friction x2": ("true", {"friction": 2.0}, {}),
    "true, damping x5": ("true", {"damping": 5.0}, {}),
    "nominal, GJ x0.1": ("nominal", {"twist_stiffness": 0.1}, {}),
    "nominal, 66 segments": ("nominal", {}, {"segments": 66}),
    "nominal, 20 substeps x 4 iterations": ("nominal", {}, {"substeps": 20, "iterations": 4}),
}


def first_macro_mm(demos, results) -> list[float]:
    """Drift vs world truth at the first macro action's end per demo (nan: not scored)."""
    from core.fidelity.rope_fit import demo_scores

    out = []
    for d, r in zip(demos, results, strict=True):
        m = None if r is None else demo_scores(d, r, 3)["first_macro_truth_m"]
        out.append(np.nan if m is None else 1e3 * m)  # diverged, or no later snapshot
    return out


def objectives(demos, results) -> list[float]:
    """The fit's objective per demo (what a rig observes; core.fidelity.sysid.score)."""
    from core.fidelity.drift import measure_drift
    from core.fidelity.sysid import FitConfig, score

    cfg = FitConfig()
    return [
        np.nan
        if r is None
        else score(
            measure_drift(d.obs, r.particles, r.gripper_poses, r.openness, cfg.frame_step), cfg
        )
        for d, r in zip(demos, results, strict=True)
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dataset", type=Path, required=True, help="a dataset made with the VBD world")
    ap.add_argument("--rope", default="rope_a")
    ap.add_argument(
        "--only", default="", help="variant names separated by ; (default: all of them)"
    )
    ap.add_argument("--json", type=Path, help="write per-demo numbers here")
    args = ap.parse_args()
    from tqdm import tqdm

    from core.data.store import Dataset
    from core.fidelity.rope_fit import play_each
    from core.fidelity.sysid import FitDemo
    from core.synth.world_rope import WorldRopeParams

    ds = Dataset.open(args.dataset)
    ids = sorted(i.id for i in ds.list_demos() if i.rope_id == args.rope)
    demos = []
    for i in ids:
        d = FitDemo.of(ds.demo(i))
        d.start = ds.demo(i).ground_truth("particles100").astype(np.float64)
        demos.append(d)
    nominal = ds.rope_params(args.rope, 0)
    world = WorldRopeParams.from_dict(ds.demo(ids[0]).ground_truth("world_rope"))
    base = {"nominal": nominal, "true": world.as_rope_params(nominal.n_particles)}
    chosen = [v.strip() for v in args.only.split(";") if v.strip()] or list(VARIANTS)
    out = {"dataset": str(args.dataset), "demos": ids, "machine": describe(), "variants": {}}
    for name in tqdm(chosen, desc="variants"):
        which, factors, options = VARIANTS[name]
        p = base[which]
        p = p.with_(**{k: getattr(p, k) * f for k, f in factors.items()})
        res = play_each(demos, p, "cpu", **options)
        out["variants"][name] = first_macro_mm(demos, res)
        out.setdefault("objective", {})[name] = objectives(demos, res)
    print(f"\n{len(ids)} {args.rope} demos of {args.dataset}, true start; first-macro drift, mm")
    print("| twin | mean | median |\n|---|---|---|")
    for name, mm in out["variants"].items():
        lost = int(np.isnan(mm).sum())
        note = f" ({lost} not scored: diverged or no later snapshot)" if lost else ""
        print(f"| {name}{note} | {np.nanmean(mm):.1f} | {np.nanmedian(mm):.1f} |")
    if {"nominal", "true params"} <= set(out["variants"]):
        # does the objective rank the two ropes per demo as world truth does?
        truth = np.subtract(out["variants"]["true params"], out["variants"]["nominal"])
        seen = np.subtract(out["objective"]["true params"], out["objective"]["nominal"])
        ok = np.isfinite(truth) & np.isfinite(seen)
        truth, seen = truth[ok], seen[ok]
        out["objective_vs_truth"] = {
            "pearson": float(np.corrcoef(seen, truth)[0, 1]),
            "same_sign": float(np.mean(np.sign(seen) == np.sign(truth))),
        }
        print(
            "nominal -> true params, per demo: objective change vs truth change Pearson "
            f"{out['objective_vs_truth']['pearson']:.2f}, same sign "
            f"{out['objective_vs_truth']['same_sign']:.0%}"
        )
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
