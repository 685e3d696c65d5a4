"""REST fuzzing with schemathesis against the OpenAPI spec served by the real `ropetwin serve`.

Starts the server on a small dataset with a write token, runs `schemathesis run` with every
check (server errors, schema conformance of responses, status codes, content types, ...) and
the token header, then checks that the server is still up and the dataset is still intact.

    .venv/bin/python benchmarks/reliability_schemathesis.py [--max-examples 50] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "reliability"))

import httpx  # noqa: E402
from bench_machine import describe
from reliability_helpers import build_dataset, check_dataset, start_server  # noqa: E402

TOKEN = "schemathesis-token-0123456789"


def run_schemathesis(max_examples: int = 50, seed: int = 0, extra: list[str] | None = None):
    work = Path(tempfile.mkdtemp(prefix="ropetwin-st-"))
    try:
        ds = build_dataset(work / "ds", n_demos=2, n_frames=6)
        server = start_server(ds, token=TOKEN)
        try:
            cmd = [
                str(Path(sys.executable).with_name("schemathesis")),
                "run",
                f"{server.api_url}/openapi.json",
                "--checks",
                "all",
                "--max-examples",
                str(max_examples),
                "--seed",
                str(seed),
                "-H",
                f"Authorization: Bearer {TOKEN}",
                "--request-timeout",
                "60",
                "--report",
                "junit",
                "--report-dir",
                str(work / "report"),
                "--no-color",
                *(extra or []),
            ]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
            seconds = time.perf_counter() - t0
            health = httpx.get(f"{server.api_url}/api/health", timeout=30).status_code
        finally:
            server.stop()
        integrity = check_dataset(ds)["problems"]
        out = proc.stdout + proc.stderr
        summary = {
            "returncode": proc.returncode,
            "seconds": round(seconds, 1),
            "health_after": health,
            "dataset_problems_after": integrity,
            "tail": out[-3000:],
            "output": out,
        }
        m = re.search(r"Test cases:\s*\n?\s*(.*)", out)
        if m:
            summary["test_cases"] = m.group(1).strip()
        return summary
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--max-examples", type=int, default=50, help="examples per operation")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args()
    res = {"machine": describe()}
    res.update(run_schemathesis(args.max_examples, args.seed))
    print(res["tail"])
    print(json.dumps({k: v for k, v in res.items() if k not in ("tail", "output")}, indent=2))
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")
    sys.exit(0 if res["returncode"] == 0 else 1)


if __name__ == "__main__":
    main()
