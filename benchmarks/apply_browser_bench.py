"""Apply -> the first new frame in a real browser tab: headless Chromium (Playwright driving
/usr/bin/chromium, the browser tests' ARGS) on the inspector as `ropetwin serve` starts it
(app.launch: the sims of the dataset's ropes are warmed at start), a 140-frame demo (the app
tests' constructed loop rope).

Each round flips crossing 0 in the Fix panel and applies it with Apply's hotkey ("a") from the
Scrub tab; the page itself times, from that keydown (its event time, a MutationObserver on the
Scrub panel's frame line, which is sent in the same update as the rope):
the corrected revision's start shown ("new playback 0/140 frames"), the first simulated frame
of the new playback shown ("new playback k/140", k >= 1) and the next animation frame after it
(drawn), and the whole playback shown ("cached playback of revision N" for the new N; an older
inspector without the revision in that line: "cached playback" after "initial"). Round 0 is the
first Apply after the server started (its warm-up done); later rounds flip back and forth.

    python benchmarks/apply_browser_bench.py [--frames 140] [--rounds 5] [--out JSON]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

from bench_machine import describe

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "app"))
sys.path.insert(0, str(ROOT / "tests"))  # tests/chromium.py

# Arms the page: from the next "a" keydown (Apply's hotkey) window.__apply resolves with the
# times (ms after that keydown) at which the Scrub panel's frame line first showed each stage.
ARM = r"""
() => {
  const marks = {};
  const LINE = /frame \d+ \/ \d+ · [\d.]+ s · [^·]+ ·/;
  const before = (LINE.exec(document.body.innerText) || [""])[0];  // "... of revision N"
  let t0 = null;
  window.__apply = new Promise((resolve) => {
    const check = (text) => {
      if (t0 === null) return;
      const now = performance.now() - t0;
      const line = (LINE.exec(text) || [""])[0];
      if (marks.start === undefined && /· (new playback 0\/\d+ frames|initial) ·/.test(line)) {
        marks.start = now;
      }
      if (marks.first === undefined && /new playback [1-9]\d*\/\d+ frames/.test(line)) {
        marks.first = now;
        marks.first_text = line;
        requestAnimationFrame(() => { marks.first_drawn = performance.now() - t0; });
      }
      const moved = line !== before || marks.start !== undefined || marks.first !== undefined;
      if (marks.whole === undefined && /cached playback/.test(line) && moved) {
        marks.whole = now;
        requestAnimationFrame(() => { obs.disconnect(); resolve(marks); });
      }
    };
    const obs = new MutationObserver((ms) => {
      for (const m of ms) {
        const el = m.target.nodeType === 3 ? m.target.parentElement : m.target;
        const text = (el && el.textContent) || "";
        if (text.includes("frame ")) check(text);
      }
    });
    obs.observe(document.body, {subtree: true, childList: true, characterData: true});
    window.addEventListener("keydown", (e) => {
      if (t0 === null && e.key.toLowerCase() === "a") {
        t0 = e.timeStamp;
        marks.key_epoch_ms = performance.timeOrigin + t0;
      }
    }, {capture: true});
    // the frame line did not change within 20 s: the tab showed the whole playback at once
    // (its rebuild ended before the tab looked) or nothing; the round reports no times
    setTimeout(() => { obs.disconnect(); resolve(Object.assign(marks, {timeout: true})); },
               20000);
  });
}
"""


def _dataset(n_frames: int) -> Path:
    spec = importlib.util.spec_from_file_location("app_fixture", ROOT / "tests/app/conftest.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.build_dataset(Path(tempfile.mkdtemp(prefix="apply-browser-")) / "ds", n_frames)


def _wait(cond, timeout: float, what: str):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(0.05)
    raise SystemExit(f"timed out after {timeout} s waiting for {what}")


def _busy(running) -> bool:
    return any(j.state in ("queued", "running") for j in running.service.jobs._jobs.values())


def _tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()
    page.get_by_role("tab", name=name, selected=True).wait_for()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=140, help="frames of the demo (30 Hz)")
    ap.add_argument("--rounds", type=int, default=5, help="Apply rounds (flip, flip back, ...)")
    ap.add_argument("--out", default="apply_browser.json", help="JSON results file")
    args = ap.parse_args()
    import warnings

    warnings.filterwarnings("ignore")
    from chromium import launch as launch_chromium
    from playwright.sync_api import sync_playwright
    from test_browser import VIEW

    from app.launch import launch

    ds = _dataset(args.frames)
    import core.sim.playback as sim_playback

    sim_playback._warm.clear()  # building the dataset left a warm sim: a server starts without
    t_launch = time.perf_counter()
    with socket.socket() as sock:  # a free port for viser
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    running = launch(ds, host="127.0.0.1", port=port, api_port=0)
    rows = []
    try:
        end = time.monotonic() + 10  # (an older server has no warm-up job: then None)
        warm = None
        while warm is None and time.monotonic() < end:
            warm = next((j for j in running.service.jobs._jobs.values() if j.kind == "warm"), None)
            time.sleep(0.05)
        with sync_playwright() as p:
            browser = launch_chromium(p)
            page = browser.new_page(viewport=VIEW)
            page.set_default_timeout(240_000)
            page.goto(running.viser_url)
            page.get_by_text("Click on crossing").wait_for()
            t_page = time.perf_counter() - t_launch
            if warm is not None:
                warm.wait(300)
            t_warm = None if warm is None else (warm.finished or time.time()) - warm.started
            (tab,) = running.viewer.wait_for_tabs(1, timeout=60)
            for k in range(args.rounds):
                # the flip in the Fix tab; Apply by its hotkey from the Scrub tab, whose frame
                # line (in the same update as the rope) says which playback is drawn
                _tab(page, "Fix")
                pending = f"pending edits ({len(tab.pending) + 1})"
                page.get_by_role("button", name="Flip over/under", exact=True).click()
                page.get_by_text(pending).first.wait_for()
                _tab(page, "Scrub")
                page.get_by_text("cached playback").first.wait_for()
                page.evaluate(ARM)
                page.keyboard.press("a")
                marks = page.evaluate("window.__apply")
                _wait(lambda: not _busy(running), 300, "the rebuild to end")
                job = max(
                    (j for j in running.service.jobs._jobs.values() if j.kind == "playback"),
                    key=lambda j: j.id,
                )
                key = marks.pop("key_epoch_ms", 0.0) / 1000.0
                times = {m: v for m, v in marks.items() if type(v) in (int, float)}
                row = {
                    "round": k,
                    **{f"{m}_s": v / 1000.0 for m, v in times.items()},
                    "job_start_after_key_s": job.started - key,
                    "job_end_after_key_s": job.finished - key,
                    "first_text": marks.get("first_text"),
                    "timeout": bool(marks.get("timeout")),
                    "load_average_1min": os.getloadavg()[0],
                }
                rows.append(row)
                print(json.dumps(row), flush=True)
            browser.close()
    finally:
        running.stop()
    res = {
        "machine": describe(),
        "cpu_count": os.cpu_count(),
        "frames": args.frames,
        "first_page_s": t_page,
        "warm_up_job_s": t_warm,
        "warm_up_built": None if warm is None else warm.result,
        "rounds": rows,
    }
    Path(args.out).write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
