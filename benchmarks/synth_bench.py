"""Time to generate a synthetic dataset preset (default: "sample", 8 demos) end to end.

Reports wall time, CPU time (this process + worker processes), the machine's load average
during the run (the machine is shared, so wall time is an upper bound) and the per-stage
time of each demo (settling, operator, world playback, snapshot render, wrist render, write).

    .venv/bin/python benchmarks/synth_bench.py [--preset sample] [--workers 2] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from bench_machine import cpu_model


def _cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--preset", default="sample")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="keep the dataset here (default: temp)")
    ap.add_argument("--json", type=Path, default=None, help="also write the result as JSON")
    args = ap.parse_args()

    from core.synth.generate import generate_dataset

    tmp = None
    if args.out is None:
        tmp = tempfile.mkdtemp(prefix="synth-bench-")
        out = Path(tmp) / args.preset
    else:
        out = args.out
        shutil.rmtree(out, ignore_errors=True)
    demos: list[dict] = []
    load0 = os.getloadavg()
    cpu0 = _cpu_seconds()
    t0 = time.perf_counter()
    ds = generate_dataset(
        out, args.preset, workers=args.workers, seed=args.seed, on_demo=demos.append
    )
    wall = time.perf_counter() - t0
    cpu = _cpu_seconds() - cpu0
    load1 = os.getloadavg()
    stages = sorted({k for d in demos for k in d["timings"]})
    result = {
        "preset": args.preset,
        "workers": args.workers,
        "demos": len(ds),
        "frames": sum(d["n_frames"] for d in demos),
        "wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        "load_avg_1min_start_end": [round(load0[0], 2), round(load1[0], 2)],
        "machine": f"{os.cpu_count()} cores, {cpu_model()}, {platform.system()}",
        "per_demo_stage_s_median": {
            k: round(statistics.median(d["timings"].get(k, 0.0) for d in demos), 2) for k in stages
        },
        "per_demo_s_median": round(statistics.median(d["seconds"] for d in demos), 1),
        "disk_MB": round(sum(p.stat().st_size for p in out.rglob("*") if p.is_file()) / 1e6, 1),
    }
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
