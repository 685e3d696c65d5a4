"""The background jobs one tab waits for: their callbacks and what its progress bar shows.

The service's job runner tells every listener about every job; a tab cares about the ones it
started (or was handed). `JobWatch` keeps those, calls `on_partial(job)` when a newer partial
result arrives, `on_done(job)` when one ends, and `on_progress(job, label)` so the progress
panel can draw it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

JobFn = Callable[[Any], None]


@dataclass
class _Watched:
    label: str
    on_done: JobFn | None
    on_partial: JobFn | None
    seen: Any = None  # the last partial handed on


class JobWatch:
    """A tab's watched jobs; `on_job` is the listener the tab registers with the service."""

    def __init__(
        self,
        on_progress: Callable[[Any, str, int], None],
        on_error: Callable[[str, str], None],
    ) -> None:
        self._jobs: dict[int, _Watched] = {}
        self._lock = threading.Lock()
        self._on_progress = on_progress  # (job, label, jobs still watched)
        self._on_error = on_error  # (title, message): a failure of the job or its callback
        self.closed = False

    def watch(
        self, job: Any, label: str, on_done: JobFn | None = None, on_partial: JobFn | None = None
    ) -> None:
        """Follow `job`: `on_done(job)` when it ends, `on_partial(job)` now if it has a partial
        result already and whenever it has a newer `job.partial` (the result so far)."""
        entry = _Watched(label, on_done, on_partial)
        with self._lock:
            self._jobs[job.id] = entry
        if job.done_event.is_set():
            self.on_job(job)
        else:
            self._on_progress(job, label, len(self._jobs))
            self._hand_partial(entry, job)  # what it has so far (it may be far along)

    def on_job(self, job: Any) -> None:
        with self._lock:
            entry = self._jobs.get(job.id)
        if entry is None or self.closed:
            return
        if job.state in ("done", "failed"):
            with self._lock:
                self._jobs.pop(job.id, None)
            if job.state == "failed":
                self._on_error(f"{entry.label} failed", job.error or "")
            self._call(entry.on_done, job, entry.label)
            self._on_progress(job, entry.label, len(self._jobs))
            return
        self._on_progress(job, entry.label, len(self._jobs))
        self._hand_partial(entry, job)

    def _hand_partial(self, entry: _Watched, job: Any) -> None:
        part = job.partial
        if entry.on_partial is not None and part is not None and part is not entry.seen:
            entry.seen = part
            self._call(entry.on_partial, job, entry.label)

    def _call(self, fn: JobFn | None, job: Any, label: str) -> None:
        if fn is None:
            return
        try:
            fn(job)
        except Exception as exc:
            self._on_error(label, f"{type(exc).__name__}: {exc}")
