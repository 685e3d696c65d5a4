"""Apply -> new playback: where the time goes, from a REST correction to "playback ready".

A 140-frame demo (the app tests' constructed loop rope, real writers) is served by the
inspector's service; each round POSTs a crossing flip to /api/demos/<id>/corrections and waits
for the service's "playback" event, and times when the rebuild job first hands on the new
revision's frames so far (its first `PartialPlayback`, frame 0 settled, which the tabs show at
once). Stages are timed by wrapping the functions that do them:
the POST (revision saved), job start (until the rebuild begins), sim build + graph capture or a
warm sim's reset, settle, the frames, writing playback.npz, and the event. The first round is
the first Apply after the server started (warp kernels cached on disk): by default after the
server's warm-up (`warm_playback_sims`, as app.launch starts it; its time is reported), with
`--cold` without it (the first Apply builds its sim). Later rounds find a warm sim
(core.sim.playback keeps built sims). Each stage is given as wall and as this process's
CPU time (the machine is shared: CPU time is what the work costs on an idle core).

    python benchmarks/apply_latency_bench.py [--frames 140] [--rounds 4] [--cold] [--out JSON]
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
import os
import tempfile
import threading
import time
from pathlib import Path

from bench_machine import describe

ROOT = Path(__file__).resolve().parent.parent


def _dataset(n_frames: int) -> Path:
    spec = importlib.util.spec_from_file_location("app_fixture", ROOT / "tests/app/conftest.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.build_dataset(Path(tempfile.mkdtemp(prefix="apply-bench-")) / "ds", n_frames)


class Stages:
    """Wall times of the wrapped calls in the current round."""

    def __init__(self) -> None:
        self.marks: dict[str, float] = {}
        self.spans: dict[str, float] = {}
        self.cpu: dict[str, float] = {}

    def wrap(self, owner, name: str, label: str) -> None:
        fn = getattr(owner, name)

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            t0, c0 = time.perf_counter(), time.process_time()
            self.marks.setdefault(label + "_start", t0)
            try:
                return fn(*args, **kwargs)
            finally:
                self.spans[label] = self.spans.get(label, 0.0) + time.perf_counter() - t0
                self.cpu[label] = self.cpu.get(label, 0.0) + time.process_time() - c0

        setattr(owner, name, timed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=140, help="frames of the demo (30 Hz)")
    ap.add_argument("--rounds", type=int, default=4, help="Apply rounds (flip, flip back, ...)")
    ap.add_argument(
        "--cold", action="store_true", help="no warm-up at start: the first Apply builds its sim"
    )
    ap.add_argument("--out", default="apply_latency.json", help="JSON results file")
    args = ap.parse_args()
    import warnings

    warnings.filterwarnings("ignore")
    from fastapi.testclient import TestClient

    import app.server.service as service_mod
    import core.pipeline as pipeline
    import core.sim.playback as sim_playback
    from app.server.rest import create_api
    from app.server.service import InspectorService
    from app.server.streaming import PartialPlayback
    from core.sim.rope import RopeSim

    ds = _dataset(args.frames)
    sim_playback._warm.clear()  # the first Apply after a server start builds its sim
    stages = Stages()
    stages.wrap(service_mod, "pipeline_rebuild", "rebuild")
    stages.wrap(RopeSim, "__init__", "build_and_capture")
    stages.wrap(RopeSim, "reset", "reset")
    stages.wrap(RopeSim, "settle", "settle")
    stages.wrap(RopeSim, "step", "frames")
    stages.wrap(pipeline, "write_playback", "write")
    service = InspectorService(ds)
    warm_s = None
    if not args.cold:
        t0 = time.perf_counter()
        job = service.warm_playback_sims()
        job.wait()
        warm_s = time.perf_counter() - t0
        print(f"warm-up at start: {warm_s:.2f} s ({job.result} sim built)", flush=True)
    ready = threading.Event()
    service.add_listener(lambda e: ready.set() if e.kind == "playback" else None)
    first: dict[int, float] = {}  # revision -> when its first partial was handed on

    def on_job(job) -> None:
        part = job.partial
        if isinstance(part, PartialPlayback) and not part.complete:
            first.setdefault(part.revision, time.perf_counter())

    service.add_job_listener(on_job)
    client = TestClient(create_api(service), raise_server_exceptions=False)
    demo = "demo_000"
    rows = []
    base = None
    for k in range(args.rounds):
        stages.marks.clear()
        stages.spans.clear()
        stages.cpu.clear()
        ready.clear()
        body = {"base": base, "author": "bench", "edits": [{"op": "flip", "crossing": 0}]}
        t0, c0 = time.perf_counter(), time.process_time()
        r = client.post(f"/api/demos/{demo}/corrections", json=body)
        t_saved = time.perf_counter() - t0
        if r.status_code != 200:
            raise SystemExit(f"POST failed: {r.status_code} {r.text}")
        base = r.json()["revision"]
        if not ready.wait(300):
            raise SystemExit("no playback event within 300 s")
        t_ready = time.perf_counter() - t0
        cpu_ready = time.process_time() - c0
        row = {
            "round": k,
            "revision": base,
            "post_s": t_saved,
            "ready_s": t_ready,
            "ready_cpu_s": cpu_ready,
            "first_frames_s": first[base] - t0 if base in first else None,
            "job_start_s": stages.marks.get("rebuild_start", t0) - t0,
            **{f"{k2}_s": v for k2, v in stages.spans.items()},
            **{f"{k2}_cpu_s": v for k2, v in stages.cpu.items()},
            "load_average_1min": os.getloadavg()[0],
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    res = {"machine": describe(), "frames": args.frames}
    res["warm_up_at_start_s"] = warm_s
    res["rounds"] = rows
    Path(args.out).write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
