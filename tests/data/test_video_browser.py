"""The wrist videos of a LeRobot export play in a real browser (headless Chromium): a `<video>`
of an exported file starts, advances and has a picture, also from an episode's start time."""

from __future__ import annotations

import functools
import json
import socket
import threading
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from data_helpers import build_dataset

from core.export.exporter import export_dataset

pytestmark = pytest.mark.browser

T = 45  # 1.5 s per episode


class _Quiet(SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:
        pass


@pytest.fixture
def served_export(tmp_path: Path):
    """A LeRobot export served over HTTP on 127.0.0.1, with a page holding its left video."""
    ds = build_dataset(tmp_path / "ds", demos=(("d0", "train"), ("d1", "val")), T=T)
    out = tmp_path / "lr"
    export_dataset(ds, out, "lerobot", progress=False)
    (out / "play.html").write_text(
        '<video id="v" muted playsinline preload="auto" '
        'src="videos/observation.images.left/chunk-000/file-000.mp4"></video>'
    )
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = ThreadingHTTPServer(("127.0.0.1", port), functools.partial(_Quiet, directory=out))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield out, f"http://127.0.0.1:{port}/play.html"
    finally:
        server.shutdown()
        server.server_close()


def test_exported_video_plays_in_chromium(served_export, browser) -> None:
    out, url = served_export
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pandas()
    start_1 = float(eps["videos/observation.images.left/from_timestamp"][1])
    page = browser.new_page()
    try:
        page.goto(url)
        error = page.evaluate(
            """() => new Promise(done => {
                const v = document.getElementById('v');
                v.onerror = () => done('error ' + (v.error && v.error.code));
                v.oncanplay = () => done(null);
                setTimeout(() => done('no frame in 20 s, state ' + v.readyState), 20000);
                if (v.readyState >= 3) done(null);
            })"""
        )
        assert error is None, f"the browser cannot decode the exported video: {error}"
        page.evaluate("document.getElementById('v').play()")
        page.wait_for_function("document.getElementById('v').currentTime > 0.3", timeout=20_000)
        state = json.loads(
            page.evaluate(
                """() => { const v = document.getElementById('v');
                return JSON.stringify({w: v.videoWidth, h: v.videoHeight, d: v.duration}); }"""
            )
        )
        assert (state["w"], state["h"]) == (32, 24)
        assert abs(state["d"] - 2 * T / 30) < 0.05
        # an episode's segment: seek to its from_timestamp and it plays on from there
        page.evaluate(f"document.getElementById('v').currentTime = {start_1}")
        page.wait_for_function(
            f"document.getElementById('v').currentTime > {start_1 + 0.2}", timeout=20_000
        )
    finally:
        page.close()
