"""Background jobs with progress (playback rebuilds, training, export) shared by REST and UI.

A job runs in its own daemon thread; it reports `progress` in [0, 1] and a message through the
callback it is given, and listeners (the viser panels) hear every change. Failures are kept
on the job (never raised into the server) so a bad request never stops it.

`shutdown` ends the running jobs at their next progress report and waits for their threads:
the server stops with no job thread left inside native code (torch, Warp) when the interpreter
finalises (a vision series still running at SIGTERM ended in `terminate called without an
active exception`, the process aborting).
"""

from __future__ import annotations

import itertools
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


class JobCancelled(RuntimeError):
    """Raised from a job's `progress` call once the runner is shutting down."""


ProgressFn = Callable[..., None]
"""`progress(fraction, message="", partial=None)`: `partial` is the result so far, for jobs whose
result can be shown before it is finished (a policy's chunk series)."""


@dataclass
class Job:
    """One unit of background work and what is known about it."""

    id: int
    kind: str
    key: str
    state: str = "queued"  # queued | running | done | failed
    progress: float = 0.0
    message: str = ""
    result: Any = None
    partial: Any = None  # the result so far, where the work can show part of it
    error: str | None = None
    rerun: bool = False
    started: float = field(default_factory=time.time)
    finished: float | None = None
    done_event: threading.Event = field(default_factory=threading.Event, repr=False)

    def wait(self, timeout: float | None = None) -> bool:
        return self.done_event.wait(timeout)

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "kind": self.kind,
            "key": self.key,
            "state": self.state,
            "progress": round(self.progress, 4),
            "message": self.message,
            "error": self.error,
        }


class JobRunner:
    """Starts jobs in threads; at most one running job per key (a second submit joins it)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._jobs: dict[int, Job] = {}
        self._active: dict[str, Job] = {}
        self._listeners: list[Callable[[Job], None]] = []
        self._threads: dict[int, threading.Thread] = {}
        self._stopping = threading.Event()

    def add_listener(self, fn: Callable[[Job], None]) -> None:
        with self._lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[Job], None]) -> None:
        with self._lock:
            if fn in self._listeners:
                self._listeners.remove(fn)

    def get(self, job_id: int) -> Job | None:
        return self._jobs.get(job_id)

    def active(self, key: str) -> Job | None:
        with self._lock:
            return self._active.get(key)

    def submit(
        self, kind: str, key: str, fn: Callable[[ProgressFn], Any], rerun: bool = False
    ) -> Job:
        """Run `fn(progress)` in a thread unless a job with the same key is running.

        With `rerun`, a submit while that job runs makes it run `fn` once more when it ends
        (so a rebuild always sees the newest input; many requests coalesce into few runs).
        """
        if self._stopping.is_set():
            raise JobCancelled("the server is stopping: no new jobs")
        with self._lock:
            running = self._active.get(key)
            if running is not None:
                if rerun:
                    running.rerun = True
                return running
            job = Job(id=next(self._ids), kind=kind, key=key)
            self._jobs[job.id] = job
            self._active[key] = job
        thread = threading.Thread(target=self._run, args=(job, fn), name=f"job-{kind}", daemon=True)
        with self._lock:
            self._threads[job.id] = thread
        thread.start()
        return job

    def shutdown(self, timeout: float = 20.0) -> bool:
        """Refuse new jobs, end the running ones at their next progress report and wait for
        their threads (at most `timeout` s in all); True when none is left running."""
        self._stopping.set()
        end = time.monotonic() + timeout
        with self._lock:
            threads = list(self._threads.values())
        for th in threads:
            th.join(max(end - time.monotonic(), 0.0))
        return not any(th.is_alive() for th in threads)

    def _notify(self, job: Job) -> None:
        with self._lock:
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(job)
            except Exception:  # a broken listener (closed tab) must not kill the job
                traceback.print_exc()

    def _run(self, job: Job, fn: Callable[[ProgressFn], Any]) -> None:
        last = [0.0]

        def progress(fraction: float, message: str = "", partial: Any = None) -> None:
            if self._stopping.is_set():
                raise JobCancelled("the server is stopping")
            job.progress = float(min(max(fraction, 0.0), 1.0))
            if message:
                job.message = message
            if partial is not None:
                job.partial = partial
            now = time.monotonic()
            if partial is not None or now - last[0] > 0.1:  # else at most ~10 per second
                last[0] = now
                self._notify(job)

        job.state = "running"
        self._notify(job)
        while True:
            try:
                job.result = fn(progress)
                job.state = "done"
                job.progress = 1.0
                job.error = None
            except Exception as exc:
                job.state = "failed"
                job.error = f"{type(exc).__name__}: {exc}"
                if not isinstance(exc, JobCancelled):
                    traceback.print_exc()
            with self._lock:
                if job.rerun and not self._stopping.is_set():
                    job.rerun = False
                    job.state = "running"
                    continue
                job.finished = time.time()
                if self._active.get(job.key) is job:
                    del self._active[job.key]
            break
        job.done_event.set()
        self._notify(job)
        with self._lock:
            self._threads.pop(job.id, None)
