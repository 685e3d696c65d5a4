"""Load: N viser websocket clients on one `ropetwin serve` while one (or every one) scrubs the
timeline at 30 fps; frame-update latency per client and the server's memory over time.

Each client is a headless tab (tests/reliability/reliability_ws.py) on 127.0.0.1. Scrubbing
sets the "Frame" slider to a random frame 30 times a second, as dragging it does; the latency
of a frame is from sending the slider value to receiving the update that shows that frame
(the rope, grippers, chunks and frame text arrive in one atomic update). Updates that viser
coalesced away because a newer frame was already queued are counted as `superseded`.

Memory: the server's RSS every second while 25 tabs stay connected, one scrubs at 30 fps and
five tabs disconnect and reconnect every 30 s (per-tab state must be freed). Every loop is
bounded by time and ends by itself.

    .venv/bin/python benchmarks/reliability_load.py [--clients 10 25] [--scrub-seconds 30]
        [--memory-seconds 600] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "reliability"))

import numpy as np  # noqa: E402
from bench_machine import describe
from reliability_helpers import build_dataset, start_server  # noqa: E402
from reliability_ws import ViserWsClient  # noqa: E402


def rss_mb(pid: int) -> float:
    """Resident memory of a process and its threads (MB), from /proc."""
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def scrub(
    client: ViserWsClient, seconds: float, n_frames: int, seed: int, fps: float = 30.0
) -> dict[str, Any]:
    """Move the Frame slider to random frames at `fps` for `seconds`; per-frame latency."""
    rng = random.Random(seed)
    uuid = client.wait_for_gui("Frame")
    sent: list[tuple[int, float]] = []
    last = -1
    t_next = time.perf_counter()
    end = t_next + seconds
    while time.perf_counter() < end:
        t = rng.randrange(n_frames)
        while t == last:
            t = rng.randrange(n_frames)
        last = t
        sent.append((t, client.send_update(uuid, value=t)))
        t_next += 1.0 / fps
        delay = t_next - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    time.sleep(1.0)  # let the last updates arrive
    lat, superseded = [], 0
    for t, ts in sent:
        a = client.first_arrival(t, ts)
        if a is None or a - ts > 2.0:  # never shown: a newer frame replaced it in the queue
            superseded += 1
        else:
            lat.append((a - ts) * 1000.0)
    return summarize(lat, len(sent), superseded)


def summarize(lat: list[float], sent: int, superseded: int) -> dict[str, Any]:
    return {
        "sent": sent,
        "shown": len(lat),
        "superseded": superseded,
        "median_ms": round(statistics.median(lat), 2) if lat else None,
        "p99_ms": round(float(np.percentile(lat, 99)), 2) if lat else None,
        "max_ms": round(max(lat), 2) if lat else None,
    }


def connect_all(port: int, n: int) -> list[ViserWsClient]:
    clients = [ViserWsClient(port).connect() for _ in range(n)]
    for c in clients:
        c.wait_for_gui("Frame", timeout=180)
    return clients


def latency_run(root: Path, n: int, seconds: float, n_frames: int, all_scrub: bool) -> dict:
    server = start_server(root)
    try:
        t0 = time.perf_counter()
        clients = connect_all(server.viser_port, n)
        connect_s = time.perf_counter() - t0
        time.sleep(2.0)
        scrubbers = clients if all_scrub else clients[:1]
        results: dict[int, dict] = {}
        threads = [
            threading.Thread(
                target=lambda i=i, c=c: results.__setitem__(i, scrub(c, seconds, n_frames, i))
            )
            for i, c in enumerate(scrubbers)
        ]
        for th in threads:
            th.start()
        for th in threads:
            th.join(seconds + 120)
        errors = [c.error for c in clients if c.error]
        for c in clients:
            c.close()
        alive = server.alive()
    finally:
        server.stop()
    per = [results[i] for i in sorted(results)]
    meds = [r["median_ms"] for r in per if r["median_ms"] is not None]
    p99s = [r["p99_ms"] for r in per if r["p99_ms"] is not None]
    return {
        "clients": n,
        "scrubbing": len(scrubbers),
        "seconds": seconds,
        "connect_all_s": round(connect_s, 1),
        "per_client": per,
        "median_of_medians_ms": round(statistics.median(meds), 2) if meds else None,
        "worst_p99_ms": max(p99s) if p99s else None,
        "superseded_total": sum(r["superseded"] for r in per),
        "sent_total": sum(r["sent"] for r in per),
        "client_errors": errors,
        "server_alive": alive,
    }


def memory_run(root: Path, n: int, seconds: float, n_frames: int, churn_every: float = 30.0):
    server = start_server(root)
    samples: list[tuple[float, float]] = []
    try:
        pid = server.proc.pid
        clients = connect_all(server.viser_port, n)
        stop = threading.Event()
        scrub_result: dict = {}

        def scrubber() -> None:
            scrub_result.update(scrub(clients[0], seconds, n_frames, 0))

        th = threading.Thread(target=scrubber)
        t0 = time.perf_counter()
        th.start()
        next_churn = t0 + churn_every
        churned = 0
        while time.perf_counter() - t0 < seconds and not stop.is_set():
            samples.append((time.perf_counter() - t0, rss_mb(pid)))
            if time.perf_counter() >= next_churn:
                for k in range(1, min(6, n)):
                    clients[k].close()
                    clients[k] = ViserWsClient(server.viser_port).connect()
                for k in range(1, min(6, n)):
                    clients[k].wait_for_gui("Frame", timeout=120)
                churned += min(5, n - 1)
                next_churn += churn_every
            time.sleep(1.0)
        th.join(120)
        samples.append((time.perf_counter() - t0, rss_mb(pid)))
        for c in clients:
            c.close()
    finally:
        server.stop()
    ts = np.array([s[0] for s in samples])
    mb = np.array([s[1] for s in samples])
    warm = ts >= min(30.0, seconds / 4)  # after connections and first caches
    half = ts >= seconds / 2
    slope = float(np.polyfit(ts[half], mb[half], 1)[0] * 60) if half.sum() > 2 else float("nan")
    third = ts >= 2 * seconds / 3
    slope3 = float(np.polyfit(ts[third], mb[third], 1)[0] * 60) if third.sum() > 2 else float("nan")
    thirds = [mb[(ts >= k * seconds / 3) & (ts < (k + 1) * seconds / 3)] for k in range(3)]
    return {
        "clients": n,
        "seconds": seconds,
        "reconnects": churned,
        "rss_mb_after_warmup": round(float(mb[warm][0]), 1) if warm.any() else None,
        "rss_mb_end": round(float(mb[-1]), 1),
        "rss_mb_max": round(float(mb.max()), 1),
        "growth_mb_after_warmup": round(float(mb[-1] - mb[warm][0]), 1) if warm.any() else None,
        "slope_mb_per_min_second_half": round(slope, 2),
        "slope_mb_per_min_last_third": round(slope3, 2),
        "rss_mb_max_per_third": [round(float(t.max()), 1) if len(t) else None for t in thirds],
        "churn_every_s": churn_every,
        "scrub": scrub_result,
        "samples": [
            (round(float(a), 1), round(float(b), 1))
            for a, b in samples[:: max(1, len(samples) // 60)]
        ],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, nargs="+", default=[10, 25], help="tabs per run")
    ap.add_argument("--scrub-seconds", type=float, default=30.0, help="scrubbing per run")
    ap.add_argument("--memory-seconds", type=float, default=600.0, help="memory run (0 = skip)")
    ap.add_argument("--frames", type=int, default=300, help="frames of the demo")
    ap.add_argument(
        "--churn-every", type=float, default=30.0, help="memory run: seconds between reconnects"
    )
    ap.add_argument("--memory-only", action="store_true", help="skip the latency runs")
    ap.add_argument("--no-all-scrub", action="store_true", help="skip the every-tab-scrubs runs")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ropetwin-load-"))
    res: dict[str, Any] = {"machine": describe(), "runs": []}
    try:
        ds = build_dataset(work / "ds", n_demos=1, n_frames=args.frames)
        for n in [] if args.memory_only else args.clients:
            for all_scrub in (False,) if args.no_all_scrub else (False, True):
                r = latency_run(ds, n, args.scrub_seconds, args.frames, all_scrub)
                res["runs"].append(r)
                print(json.dumps({k: v for k, v in r.items() if k != "per_client"}), flush=True)
        if args.memory_seconds > 0:
            res["memory"] = memory_run(
                ds, max(args.clients), args.memory_seconds, args.frames, args.churn_every
            )
            print(
                json.dumps({k: v for k, v in res["memory"].items() if k != "samples"}), flush=True
            )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if args.json:
        args.json.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
