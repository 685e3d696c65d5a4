"""System identification and re-grounding on the paper preset (issue 13, docs/benchmarks.md).

For one rope: fit its twin parameters on its first `--fit-demos` train demos (CMA-ES over the
wrist pixels and later snapshots, core.fidelity.sysid), then score on its val/test demos:
nominal vs fitted vs the world's true parameters, and the fitted twin re-grounded at each later
snapshot from the rope perceived there and (oracle) from the world rope there. Starts:
"perceived" (the demo's perception: what a user has) and/or "truth" (ground_truth/particles100:
physics only). Fit time is wall and CPU of this process, with the load average named.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/sysid_bench.py --dataset sessions/paper_fidelity \\
        --rope rope_a --fit-demos 8 --budget 37 --popsize 6 --start perceived \\
        --json benchmarks/results/sysid_rope_a_perceived.json --plot docs/results/sysid/rope_a
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from bench_machine import describe


def _load() -> str:
    return " ".join(f"{v:.1f}" for v in os.getloadavg())


def fit_demos(ds, ids, start: str):
    from core.fidelity.sysid import FitDemo

    out = []
    for i in ids:
        d = FitDemo.of(ds.demo(i))
        if start == "truth":
            d.start = ds.demo(i).ground_truth("particles100").astype(np.float64)
        out.append(d)
    return out


def run(args, start: str) -> dict:
    from core.data.store import Dataset
    from core.fidelity.rope_fit import (
        demo_scores,
        play_each,
        play_one,
        plot_report,
        reground_seeds,
        summarize,
        whole_starts,
    )
    from core.fidelity.sysid import FitConfig, search
    from core.synth.world_rope import WorldRopeParams

    ds = Dataset.open(args.dataset)
    infos = [i for i in ds.list_demos() if i.rope_id == args.rope]
    train = sorted(i.id for i in infos if i.split == "train")[: args.fit_demos]
    held = sorted(i.id for i in infos if i.split in ("val", "test") and i.id not in train)
    if args.fit_ids:
        train = args.fit_ids.split(",")
    if args.held_out_ids:
        held = args.held_out_ids.split(",")
    if args.held_out:
        held = held[: args.held_out]
    t0 = time.perf_counter()
    demos = fit_demos(ds, train, start)
    heldd = fit_demos(ds, held, start)
    t_obs = time.perf_counter() - t0
    nominal = ds.rope_params(args.rope, 0)
    demos, skipped = whole_starts(demos, nominal.length)  # as fit-rope does
    partial = whole_starts(heldd, nominal.length)[1]
    cfg = FitConfig(
        budget=args.budget,
        popsize=args.popsize,
        frame_step=args.frame_step,
        start_repeats=args.start_repeats,
        seed=args.seed,
    )
    load0 = _load()
    trace = search(
        demos,
        nominal,
        cfg,
        progress=lambda n, tot, tr: print(
            f"[{start}] {n}/{tot} best {tr.best_f:.3f} ({time.perf_counter() - t0:.0f} s, "
            f"load {_load()})",
            flush=True,
        ),
    )
    load1 = _load()
    fitted = nominal.with_(**(trace.best or {}))
    truth = WorldRopeParams.from_dict(ds.demo(train[0]).ground_truth("world_rope"))
    true_twin = truth.as_rope_params(nominal.n_particles).with_(name=nominal.name)
    variants = {"nominal": nominal, "fitted": fitted, "true_params": true_twin}
    rows = {v: play_each(heldd, p, cfg.device) for v, p in variants.items()}
    evals = {}
    for k, d in enumerate(heldd):
        e = {
            v: None if rows[v][k] is None else demo_scores(d, rows[v][k], cfg.frame_step)
            for v in variants
        }
        seeds = reground_seeds(d, nominal.length)
        if seeds:
            res = play_one(d, fitted, cfg.device, seeds)
            e["reground"] = None if res is None else demo_scores(d, res, cfg.frame_step)
        e["reground_skipped"] = [o.frame for o in d.obs.snapshots if o.frame not in seeds]
        oracle = {o.frame: d.obs.truth[o.frame] for o in d.obs.snapshots if o.frame < len(d.poses)}
        if oracle:
            res = play_one(d, fitted, cfg.device, oracle)
            e["reground_truth"] = None if res is None else demo_scores(d, res, cfg.frame_step)
        evals[d.demo_id] = e
    summary = summarize(evals)
    for v in ("true_params", "reground_truth"):
        rows_v = {i: {"reground": e[v]} for i, e in evals.items() if v in e}
        if rows_v:
            summary[v] = summarize(rows_v)["reground"]
    whole = summarize({i: e for i, e in evals.items() if i not in partial})
    report = {
        "rope_id": args.rope,
        "start": start,
        "fit_demos": [d.demo_id for d in demos],
        "skipped_demos": skipped,
        "held_out_demos": held,
        "held_out_partial_starts": partial,
        "summary_whole_starts": whole,
        "config": {**cfg.__dict__, "keys": list(cfg.keys)},
        "trace": trace.to_dict(),
        "objective_before": trace.start_f,
        "objective_after": trace.best_f,
        "params_before": nominal.to_dict(),
        "params_after": fitted.to_dict(),
        "true_params": truth.to_dict(),
        "held_out": evals,
        "summary": summary,
        "observations_s": t_obs,
        "fit_wall_s": trace.seconds,
        "fit_cpu_s": trace.cpu_seconds,
        "load_before": load0,
        "load_after": load1,
        "machine": describe(),
        "sim_commit": os.popen("git rev-parse --short HEAD").read().strip(),
    }
    if args.plot:
        out = Path(f"{args.plot}_{start}.png")
        out.parent.mkdir(parents=True, exist_ok=True)
        plot_report(report, out)
    return report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dataset", type=Path, default=Path("sessions/paper_fidelity"))
    ap.add_argument("--rope", default="rope_a")
    ap.add_argument("--fit-demos", type=int, default=8, help="train demos to fit on")
    ap.add_argument("--held-out", type=int, default=0, help="at most this many (0 = all)")
    ap.add_argument(
        "--start-repeats",
        type=int,
        default=1,
        help="score each candidate on each fit demo from this many starts (the others nudged "
        "0.1 mm): averages out the demos' chaos",
    )
    ap.add_argument("--fit-ids", default="", help="comma list: fit on these demos instead")
    ap.add_argument("--held-out-ids", default="", help="comma list: score these demos instead")
    ap.add_argument("--budget", type=int, default=37, help="candidates simulated in all")
    ap.add_argument("--popsize", type=int, default=6)
    ap.add_argument(
        "--seed", type=int, default=1, help="the search's random seed (runs differ by seed)"
    )
    ap.add_argument("--frame-step", type=int, default=3, help="every k-th wrist frame")
    ap.add_argument("--start", choices=["perceived", "truth", "both"], default="perceived")
    ap.add_argument("--json", type=Path, help="write the results here")
    ap.add_argument("--plot", help="PNG prefix: <prefix>_<start>.png")
    args = ap.parse_args()
    starts = ["perceived", "truth"] if args.start == "both" else [args.start]
    out = {s: run(args, s) for s in starts}
    for s, r in out.items():
        print(
            f"== start {s}: fit {r['fit_wall_s']:.0f} s wall, {r['fit_cpu_s']:.0f} s CPU "
            f"(load {r['load_before']} -> {r['load_after']})"
        )
        for v, row in r["summary"].items():
            print(
                f"  {v:<15} "
                + " ".join(
                    f"{k}={'-' if x is None else round(x * 1e3 if k.endswith('_m') else x, 2)}"
                    for k, x in row.items()
                )
            )
        if r["held_out_partial_starts"]:
            first = {v: row["first_macro_truth_m"] for v, row in r["summary_whole_starts"].items()}
            print(f"  without the partial starts {list(r['held_out_partial_starts'])}: {first}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
