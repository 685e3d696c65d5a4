"""The inspector stops cleanly on SIGTERM (issue 14 item 9): running jobs end at their next
progress report and their threads are joined before the interpreter finalises, so no job
thread is inside torch or Warp then (a vision series still running at SIGTERM used to end in
`terminate called without an active exception` and an abort)."""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import httpx
import pytest
from test_cli_serve import _free_port, _start

from app.server.jobs import JobCancelled, JobRunner


def test_shutdown_ends_running_jobs_and_refuses_new_ones() -> None:
    runner = JobRunner()
    inside = threading.Event()

    def long_work(progress) -> None:
        while True:  # reports progress like every job here (frames, steps, demos)
            inside.set()
            progress(0.5, "working")
            time.sleep(0.01)

    job = runner.submit("series", "k", long_work)
    assert inside.wait(30)
    assert runner.shutdown(timeout=30)
    assert job.done_event.is_set() and job.state == "failed" and "stopping" in job.error
    with pytest.raises(JobCancelled):
        runner.submit("series", "k2", long_work)


def test_sigterm_while_a_job_runs_exits_cleanly(dataset: Path) -> None:
    port, api_port = _free_port(), _free_port()
    proc, seen = _start([str(dataset), "--port", str(port), "--api-port", str(api_port)])
    try:
        body = {"base": None, "author": "t", "edits": [{"op": "flip", "crossing": 0}]}
        r = httpx.post(f"{seen['api']}/api/demos/demo_000/corrections", json=body, timeout=60)
        assert r.status_code == 200, r.text  # starts the playback rebuild (Warp) in a job
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=300)
        rest = proc.stdout.read()
        assert rc == 0, rest[-6000:]
        assert "stopping ..." in rest, rest[-6000:]
        for bad in ("terminate called", "Fatal Python error", "Traceback", "Timeout ("):
            assert bad not in rest, rest[-6000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
