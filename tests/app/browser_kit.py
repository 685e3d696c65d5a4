"""Serving a copy of a dataset with one tab open on its first demo, for the browser test modules
beside test_browser.py (`wait_for` is browser_ready's, re-exported)."""

from __future__ import annotations

import contextlib
import shutil
from pathlib import Path

from browser_ready import ready_deadline, wait_for
from test_browser import VIEW


@contextlib.contextmanager
def serve_tab(launched, browser, template: Path, dataset: Path, no_runs: bool = False, **kw):
    """Copy `template` (without its runs if `no_runs`) to `dataset`, serve it and open one
    tab; yields (running, page, session) once the tab shows its first demo."""
    ignore = shutil.ignore_patterns("runs") if no_runs else None
    shutil.copytree(template, dataset, ignore=ignore)
    with launched(dataset, **kw) as running:
        page = browser.new_page(viewport=VIEW)
        try:
            page.goto(running.viser_url)
            deadline = ready_deadline()
            (session,) = running.viewer.wait_for_tabs(1, timeout=deadline)
            wait_for(lambda: session.demo_id is not None, deadline, "the first demo to open")
            page.get_by_text("Click on crossing").wait_for(timeout=deadline * 1000)
            yield running, page, session
        finally:
            page.close()
