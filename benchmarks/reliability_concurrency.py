"""Concurrency: several clients editing at once through the real server, on one demo and on
different demos. Every accepted edit must be in the revision log exactly once, stale bases must
get 409, and the final state must equal a replay of the log from the perception skeleton.

REST clients post `move` edits (each carries a unique tag) on the base they last saw; on 409
they re-read the latest revision and try again with a new edit. Every 5th request is sent on
a deliberately stale base, which must be refused. Websocket clients (viser, `--ws-clients`)
stay connected during the run and must keep receiving the revision updates the REST edits
trigger (edits made through REST appear in open browsers).

    .venv/bin/python benchmarks/reliability_concurrency.py [--clients 4] [--edits 250]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "reliability"))

import httpx  # noqa: E402
import numpy as np  # noqa: E402
from reliability_helpers import (  # noqa: E402
    build_dataset,
    check_dataset,
    move_edit,
    replay_revisions,
    start_server,
)


def rest_client(
    api: str, demo_id: str, n_edits: int, client: int, out: dict, barrier: threading.Barrier
) -> None:
    """Make `n_edits` accepted edits; count 409s; send a stale base every 5th request."""
    accepted: list[tuple[int, int]] = []  # (revision, tag)
    stale_ok = stale_bad = conflicts = errors = 0
    latencies = []
    tag = client * 1_000_000
    with httpx.Client(timeout=60) as http:
        base = http.get(f"{api}/api/demos/{demo_id}").json()["revision"]
        barrier.wait()
        sent = 0
        while len(accepted) < n_edits:
            sent += 1
            tag += 1
            deliberate = sent % 5 == 0 and base is not None
            use_base = (base - 1 if base > 1 else None) if deliberate else base
            body = {"base": use_base, "author": f"c{client}", "edits": [move_edit(tag % 40, tag)]}
            t = time.perf_counter()
            r = http.post(f"{api}/api/demos/{demo_id}/corrections", json=body)
            latencies.append(time.perf_counter() - t)
            if r.status_code == 200:
                if deliberate:
                    stale_bad += 1  # a stale base was accepted: a lost update
                base = r.json()["revision"]
                accepted.append((base, tag))
            elif r.status_code == 409:
                if deliberate:
                    stale_ok += 1
                else:
                    conflicts += 1
                base = http.get(f"{api}/api/demos/{demo_id}").json()["revision"]
            else:
                errors += 1
                if errors > 20:
                    break
    out[client] = {
        "demo": demo_id,
        "accepted": accepted,
        "conflicts_409": conflicts,
        "deliberate_stale_refused": stale_ok,
        "deliberate_stale_accepted": stale_bad,
        "errors": errors,
        "latencies": latencies,
    }


def run_mode(root: Path, demos: list[str], n_edits: int, ws_clients: int = 0) -> dict[str, Any]:
    """One server, len(demos) clients (client i edits demos[i]); checks the log afterwards."""
    server = start_server(root)
    ws = None
    try:
        if ws_clients:
            from reliability_ws import WsFleet

            ws = WsFleet(server.viser_port, ws_clients)
            ws.start()
        out: dict[int, dict] = {}
        barrier = threading.Barrier(len(demos))
        threads = [
            threading.Thread(target=rest_client, args=(server.api_url, d, n_edits, i, out, barrier))
            for i, d in enumerate(demos)
        ]
        t0 = time.perf_counter()
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        seconds = time.perf_counter() - t0
        served = {
            d: httpx.get(f"{server.api_url}/api/demos/{d}/skeleton", timeout=60).json()
            for d in set(demos)
        }
        ws_stats = ws.stop() if ws is not None else None
        ws = None
    finally:
        if ws is not None:
            ws.stop()
        server.stop()
    problems: list[str] = []
    report = check_dataset(root)
    problems += report["problems"]
    for d in sorted(set(demos)):
        log = report["revisions"][d]
        tags = [e.get("tag") for rev in log for e in rev["edits"]]
        accepted = [(n, t) for c in out.values() if c["demo"] == d for n, t in c["accepted"]]
        if len(log) != len(accepted):
            problems.append(f"{d}: {len(log)} revisions in the log, {len(accepted)} accepted")
        by_number = {rev["number"]: rev for rev in log}
        for n, t in accepted:
            rev = by_number.get(n)
            if rev is None or [e.get("tag") for e in rev["edits"]] != [t]:
                problems.append(f"{d}: accepted edit {t} is not revision {n}")
        if len(set(tags)) != len(tags):
            problems.append(f"{d}: some edit appears twice in the log")
        replayed, stored = replay_revisions(root, d)
        if not np.allclose(replayed, stored, atol=1e-9):
            problems.append(f"{d}: final skeleton differs from a replay of the log")
        if not np.allclose(np.asarray(served[d]["nodes"]), stored, atol=1e-6):
            problems.append(f"{d}: served skeleton differs from the last revision")
        if served[d]["revision"] != len(log):
            problems.append(
                f"{d}: server says revision {served[d]['revision']}, log has {len(log)}"
            )
    lat = [x for c in out.values() for x in c["latencies"]]
    res = {
        "clients": len(demos),
        "demos": sorted(set(demos)),
        "edits_per_client": n_edits,
        "accepted": sum(len(c["accepted"]) for c in out.values()),
        "conflicts_409": sum(c["conflicts_409"] for c in out.values()),
        "deliberate_stale_refused": sum(c["deliberate_stale_refused"] for c in out.values()),
        "deliberate_stale_accepted": sum(c["deliberate_stale_accepted"] for c in out.values()),
        "errors": sum(c["errors"] for c in out.values()),
        "seconds": round(seconds, 1),
        "post_latency_ms_median": round(1000 * statistics.median(lat), 1) if lat else None,
        "post_latency_ms_p99": round(1000 * float(np.percentile(lat, 99)), 1) if lat else None,
        "problems": problems[:20],
    }
    if ws_stats is not None:
        res["websocket"] = ws_stats
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=4, help="REST clients")
    ap.add_argument("--edits", type=int, default=250, help="accepted edits per client")
    ap.add_argument("--ws-clients", type=int, default=2, help="viser websocket clients")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ropetwin-conc-"))
    try:
        res: dict[str, Any] = {"machine": f"{platform.node()} ({os.cpu_count()} cores)"}
        ds = build_dataset(work / "same", n_demos=1, n_frames=6)
        res["same_demo"] = run_mode(ds, ["demo_000"] * args.clients, args.edits, args.ws_clients)
        print(json.dumps(res["same_demo"], indent=2), flush=True)
        ds = build_dataset(work / "diff", n_demos=args.clients, n_frames=6)
        ids = [f"demo_{i:03d}" for i in range(args.clients)]
        res["different_demos"] = run_mode(ds, ids, args.edits, args.ws_clients)
        print(json.dumps(res["different_demos"], indent=2), flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
