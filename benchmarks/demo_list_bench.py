"""The inspector's first demo list: with and without the perception summaries.

Works on a hard-linked copy of DATASET (the original is never written), from which every
`derived/perception_summary.json` is removed. Each measurement is a new process (nothing cached
in memory): first the list without summaries (it parses each perception.json and writes the
summary), then the list with them.

    .venv/bin/python benchmarks/demo_list_bench.py [DATASET] [--repeats 3] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from bench_machine import describe

from core.perception.derived import SUMMARY_FILE

TIMED = """
import sys, time
from app.server.service import InspectorService
s = InspectorService(sys.argv[1])
t = time.perf_counter()
rows = s.list_demos()
print(len(rows), time.perf_counter() - t)
"""


def first_list(dataset: Path) -> tuple[int, float]:
    """(demos listed, seconds of the first list_demos) in a fresh interpreter."""
    out = subprocess.run(
        [sys.executable, "-c", TIMED, str(dataset)], check=True, capture_output=True, text=True
    ).stdout.split()
    return int(out[0]), float(out[1])


def drop_summaries(dataset: Path) -> int:
    files = list(dataset.glob(f"demos/*/derived/{SUMMARY_FILE}"))
    for f in files:
        f.unlink()
    return len(files)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path, nargs="?", default=Path("sessions/paper"))
    ap.add_argument("--repeats", type=int, default=3, help="runs of each case (median reported)")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ropetwin_list_"))
    try:
        copy = work / args.dataset.name
        shutil.copytree(args.dataset, copy, copy_function=os.link)  # hard links: no disk cost
        cold, warm, n = [], [], 0
        for _ in range(args.repeats):
            drop_summaries(copy)
            n, t = first_list(copy)
            cold.append(t)
            warm.append(first_list(copy)[1])
        res = {
            "machine": describe(),
            "load_average": os.getloadavg()[0],
            "dataset": str(args.dataset),
            "demos": n,
            "first_list_without_summaries_s": round(statistics.median(cold), 3),
            "first_list_with_summaries_s": round(statistics.median(warm), 3),
            "runs": {"without": cold, "with": warm},
        }
    finally:
        shutil.rmtree(work, ignore_errors=True)
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
