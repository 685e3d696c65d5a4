"""Inspector benchmark: server-side ms per frame update while scrubbing, and whether 30 fps
playback keeps up, with a 100-particle rope, two grippers and three chunks on screen.

A real headless Chromium tab is connected (so every update is serialised and sent over the
websocket). The human chunk is real; the two policy chunks come from the dataset's runs when
it has a particle and a vision run, else from stand-ins of the same shape (the drawing cost does
not depend on where a chunk came from; the output says which was used).

    .venv/bin/python benchmarks/app_bench.py [--dataset DIR] [--updates 600] [--seconds 10]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_machine import describe

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # tests/chromium.py: the browser tests' Chromium


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _bench_dataset(n_frames: int) -> Path:
    """The app tests' constructed two-demo dataset, with n_frames per demo."""
    spec = importlib.util.spec_from_file_location("app_fixture", ROOT / "tests/app/conftest.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = Path(tempfile.mkdtemp(prefix="app-bench-")) / "ds"
    return mod.build_dataset(out, n_frames=n_frames)


def _stand_in_series(session, variant: str, offset: float):
    from app.server.compare import ChunkSeries

    n = session.n_frames
    chunks = np.stack([session.human_chunk(t) for t in range(n)]).astype(np.float64)
    chunks[:, :, [0, 8]] += offset
    return ChunkSeries(f"stand-in-{variant}", variant, chunks, np.full(n, 0.01), np.zeros(n))


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, default=None, help="dataset (default: constructed)")
    ap.add_argument("--frames", type=int, default=300, help="frames of the constructed demos")
    ap.add_argument("--updates", type=int, default=600, help="scrub updates to time")
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds of 30 fps playback")
    ap.add_argument("--live-seconds", type=float, default=5.0, help="seconds of Live playback")
    ap.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = ap.parse_args()

    from chromium import launch as launch_chromium
    from playwright.sync_api import sync_playwright

    from app.launch import launch

    dataset = args.dataset or _bench_dataset(args.frames)
    running = launch(dataset, port=_free_port(), api_port=0)
    results: dict = {"machine": describe()}
    try:
        with sync_playwright() as p:
            browser = launch_chromium(p)
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(running.viser_url)
            (s,) = running.viewer.wait_for_tabs(1, 60)
            end = time.monotonic() + 120
            while (s.demo_id is None or s.playback is None) and time.monotonic() < end:
                time.sleep(0.1)
            time.sleep(2.0)
            runs = {r["variant"]: r["name"] for r in running.service.list_runs()}
            source = "runs"
            for variant in ("particles", "vision"):
                if variant in runs:
                    s.select_run(variant, runs[variant])
            end = time.monotonic() + 600
            while time.monotonic() < end and any(
                variant in runs and s.series[variant] is None for variant in ("particles", "vision")
            ):
                time.sleep(0.2)
            for variant, off in (("particles", 0.02), ("vision", -0.02)):
                if s.series[variant] is None:
                    s.show_series(variant, _stand_in_series(s, variant, off))
                    source = "stand-in"
            n = s.n_frames
            results.update(
                {
                    "dataset": str(dataset),
                    "n_frames": n,
                    "n_particles": int(s.playback.particles.shape[1]),
                    "chunks": f"human + particles + vision ({source})",
                }
            )
            # Scrubbing: random jumps over the cached playback (what dragging the slider does).
            rng = np.random.default_rng(0)
            for t in range(20):  # warm-up
                s.show_frame(t)
            ms = [s.show_frame(int(t)) for t in rng.integers(0, n, args.updates)]
            results["scrub_ms"] = {
                "median": statistics.median(ms),
                "p95": _pct(ms, 95),
                "max": max(ms),
                "updates": len(ms),
            }
            # 30 fps playback of the cached playback.
            s.panels.scrub.set_frame(0)
            s.frame_ms.clear()
            s.frame_ms = __import__("collections").deque(maxlen=100000)
            s.set_playing(True)
            time.sleep(args.seconds)
            s.set_playing(False)
            s.stop_playing()
            shown = len(s.frame_ms)
            results["playback_30fps"] = {
                "seconds": args.seconds,
                "frames_shown": shown,
                "fps": shown / args.seconds,
                "ms_median": statistics.median(s.frame_ms),
                "ms_p95": _pct(list(s.frame_ms), 95),
            }
            # Live: the XPBD sim stepped in the server while playing.
            s.set_live(True)
            s.panels.scrub.set_frame(0)  # builds + settles the sim (not timed)
            s.frame_ms.clear()
            s.set_playing(True)
            time.sleep(args.live_seconds)
            s.set_playing(False)
            s.stop_playing()
            shown = len(s.frame_ms)
            results["live_playback"] = {
                "seconds": args.live_seconds,
                "frames_shown": shown,
                "fps": shown / args.live_seconds,
                "ms_median": statistics.median(s.frame_ms),
            }
            browser.close()
    finally:
        running.stop()
    print(json.dumps(results, indent=2))
    sc, pb, lv = results["scrub_ms"], results["playback_30fps"], results["live_playback"]
    print()
    print("| measure | value |")
    print("|---|---|")
    print(
        f"| scrub: server ms per frame update (median / p95 / max, {sc['updates']} updates) | "
        f"{sc['median']:.2f} / {sc['p95']:.2f} / {sc['max']:.2f} |"
    )
    print(
        f"| 30 fps playback: frames shown per second ({pb['seconds']:.0f} s) | {pb['fps']:.1f} "
        f"(update median {pb['ms_median']:.2f} ms, p95 {pb['ms_p95']:.2f} ms) |"
    )
    print(
        f"| Live (XPBD stepped in the server) frames per second | {lv['fps']:.1f} "
        f"(median {lv['ms_median']:.1f} ms per frame incl. sim step) |"
    )
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
