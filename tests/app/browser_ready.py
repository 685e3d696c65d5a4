"""Readiness for the browser tests: wait on a signal, with a deadline that allows for a cold
Warp kernel cache and a loaded machine (issue 14 item 14), instead of a fixed 30 s.

A fresh machine compiles Warp's kernels on their first use (25-40 s each module set on two
busy cores) and Chromium's software rasteriser starts slowly under load; a test that waits
30 s for the first tab's camera then fails although nothing is wrong.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

BASE_S = 60.0  # a quiet machine with a warm cache needs a few seconds
COLD_CACHE_S = 180.0  # Warp compiles its kernel modules once per machine
MAX_S = 600.0  # below pytest's own per-test timeout (900 s), so a wait fails with its reason


def warp_cache_is_cold() -> bool:
    """True when Warp's kernel cache holds no compiled module yet."""
    import warp as wp

    wp.init()
    cache = Path(wp.config.kernel_cache_dir or Path.home() / ".cache" / "warp")
    return not any(cache.rglob("*.o")) and not any(cache.rglob("*.so"))


def ready_deadline(base: float = BASE_S) -> float:
    """Seconds to wait for a tab to become ready: `base`, times the load per core when the
    machine is busier than its cores, plus COLD_CACHE_S while Warp's cache is cold (at most
    MAX_S)."""
    load = os.getloadavg()[0] / max(os.cpu_count() or 1, 1)
    wait = base * max(1.0, load) + (COLD_CACHE_S if warp_cache_is_cold() else 0.0)
    return min(wait, MAX_S)


def wait_for(cond: Callable[[], Any], timeout: float, what: str, poll: float = 0.1) -> Any:
    """Poll `cond` until it returns something truthy (returned); AssertionError naming `what`."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


def camera_reported(session) -> bool:
    """The browser has reported its camera (the tab's first render is done)."""
    try:
        cam = session.client.camera
        np.asarray(cam.position)
    except AssertionError:  # viser: not reported yet
        return False
    return True


CANVAS_SHOWN_JS = """() => {
  let e = document.querySelector("canvas");
  if (!e) return false;
  for (; e; e = e.parentElement) {
    if (parseFloat(getComputedStyle(e).opacity) < 1) return false;
  }
  return true;
}"""


def canvas_shown(page) -> bool:
    """The 3D view is on the page and has faded in (viser fades the canvas in; a screenshot
    taken during the fade sees a washed-out scene, and back-to-back screenshots can hold the
    fade, so the pixel checks start after it)."""
    try:
        return bool(page.evaluate(CANVAS_SHOWN_JS))
    except Exception:  # the page is navigating
        return False


def wait_tab_ready(running, page, timeout: float | None = None):
    """Open the inspector in `page` and wait until its tab has a demo, the browser has
    reported its camera and the 3D view has faded in; returns the tab. The deadline is
    `ready_deadline()` by default."""
    timeout = ready_deadline() if timeout is None else timeout
    end = time.monotonic() + timeout
    page.goto(running.viser_url)
    (session,) = running.viewer.wait_for_tabs(1, timeout=max(end - time.monotonic(), 1))
    wait_for(lambda: session.demo_id is not None, end - time.monotonic(), "the first demo")
    wait_for(lambda: camera_reported(session), end - time.monotonic(), "the client's camera")
    wait_for(lambda: canvas_shown(page), end - time.monotonic(), "the 3D view", poll=0.5)
    return session
