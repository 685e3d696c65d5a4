"""Kill a real `ropetwin serve` a few times while corrections are saved; nothing acknowledged
may be lost. (The full 200-kill run with exports is benchmarks/reliability_crash.py.)

    .venv/bin/python examples/reliability_crash_check.py [--kills 5] [--out /tmp/ropetwin_crash]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "reliability"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from reliability_crash import crash_corrections  # noqa: E402
from reliability_helpers import build_dataset, check_dataset  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kills", type=int, default=5, help="SIGKILLs of the server")
    ap.add_argument("--out", type=Path, default=Path("/tmp/ropetwin_crash"), help="dataset")
    args = ap.parse_args()
    shutil.rmtree(args.out, ignore_errors=True)
    ds = build_dataset(args.out, n_demos=2, n_frames=6)
    res = crash_corrections(ds, args.kills, seed=0)
    print(json.dumps({k: v for k, v in res.items() if k != "problems"}, indent=2))
    print("problems:", res["problems"] or "none")
    print("dataset check after the kills:", check_dataset(ds)["problems"] or "clean")


if __name__ == "__main__":
    main()
