"""What a new user hits in the inspector, checked in headless Chromium (issue 14 items 1, 2,
5, 7): a demo that cannot be shown, the step keys and the camera, the default view, whole
warnings. One inspector for the module; the tests run in order."""

from __future__ import annotations

import contextlib
import io
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from browser_ready import camera_reported, ready_deadline, wait_for, wait_tab_ready

pytestmark = pytest.mark.browser

VIEW = {"width": 1280, "height": 800}
BROKEN = "demo_001"
SPOILT = "snapshot/cam1/depth.png"  # the file of BROKEN that cannot be read
LONG_WARNING = (
    "ambiguous strand pairing at a crossing near (u, v) = (0.123, 0.456) m where two strands "
    "run side by side for a long stretch and the end of this sentence must stay readable"
)


def _broken_copy(template: Path, out: Path) -> Path:
    """The template with demo_001 given a real snapshot whose cam1/depth.png is corrupt and no
    derived results (as a person who lost derived/ and has one bad file), and demo_000 given a
    long warning."""
    import json

    from core.synth.knots import make_layout
    from core.synth.render import default_wrist_cameras, render_snapshot

    shutil.copytree(template, out)
    demo = out / "demos" / BROKEN
    lay = make_layout("loop", 0.8, 0.005, np.random.default_rng(1))
    cams = default_wrist_cameras(4)
    render_snapshot(demo / "snapshot", lay.centerline, lay.radius, (0.8, 0.2, 0.15), cams)
    shutil.copy(demo / SPOILT, out.parent / "good_depth.png")
    (demo / SPOILT).write_bytes(b"\x89PNG\r\n\x1a\n not an image")
    shutil.rmtree(demo / "derived")
    perception = out / "demos" / "demo_000" / "derived" / "perception.json"
    doc = json.loads(perception.read_text())
    doc["diagnostics"]["warnings"] = [LONG_WARNING]
    perception.write_text(json.dumps(doc))
    for cache in (out / "demos").glob("*/derived/perception_summary.json"):
        cache.unlink()
    return out


@pytest.fixture(scope="module")
def app(template_dataset: Path, launched, browser, tmp_path_factory):
    dataset = _broken_copy(template_dataset, tmp_path_factory.mktemp("ux") / "ds")
    with launched(dataset) as running:
        page = browser.new_page(viewport=VIEW)
        try:
            session = wait_tab_ready(running, page)
            yield running, page, session, dataset
        finally:
            page.close()


def _open(session, demo_id: str) -> None:
    """Open a demo as the Demo picker does (its action; picking in the dropdown itself is
    covered by test_browser.py, and clicks on a busy software-rendered page miss)."""
    if session.demo_id != demo_id:
        session.guarded(session.open_demo, demo_id)
    wait_for(lambda: session.demo_id == demo_id, ready_deadline(), f"{demo_id} to open")


def _screenshot(page) -> np.ndarray:
    from PIL import Image

    png = page.screenshot(timeout=180_000)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)


def _red_pixels(page) -> int:
    """Pixels of the rope's red (its tube and its points in the cloud) left of the panel.
    Polled 10 s apart: back-to-back screenshots of the software-rendered page can hold viser's
    fade-in of the scene (a washed-out view)."""
    img = _screenshot(page)[:, :900]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(np.sum((r > 140) & (g < 110) & (b < 100) & (r - g > 70)))


def test_a_demo_that_fails_to_load_clears_the_scene_and_keeps_the_fix(app) -> None:
    running, page, session, dataset = app
    # The broken demo is listed first (it has a warning); show the good one, then go back.
    if session.demo_id == BROKEN:
        wait_for(lambda: session.problem and session.problem["state"] == "failed", 120, "failure")
    _open(session, "demo_000")
    wait_for(lambda: session.layers._crossing_nodes is not None, 60, "demo_000's crossing")
    wait_for(lambda: _red_pixels(page) > 150, 120, "demo_000's rope on the page", poll=10.0)
    _open(session, BROKEN)
    wait_for(
        lambda: session.problem is not None and session.problem["state"] == "failed",
        ready_deadline(),
        "processing the broken demo to fail",
    )
    # The panel keeps the file and what is wrong, and the step that fixes it.
    page.get_by_text("cannot be shown").first.wait_for(timeout=30_000)
    text = page.locator("body").inner_text().replace("\u200b", "")
    assert "cam1/depth.png" in text and "not a PNG" in text, text[-2000:]
    assert f"ropetwin process {dataset} --demo {BROKEN}" in text
    # Nothing of demo_000 is left to see or click.
    assert session.layers._nodes is None and session.layers._crossing_nodes is None
    assert not session.layers._rope.visible and not session.layers._skeleton_extra
    wait_for(lambda: _red_pixels(page) < 20, 120, "the old rope and cloud to go", poll=10.0)
    time.sleep(6.5)  # longer than a toast stays
    assert page.get_by_text("cannot be shown").first.is_visible()
    # The step works: put the good file back and press "Process again".
    shutil.copy(dataset.parent / "good_depth.png", dataset / "demos" / BROKEN / SPOILT)
    page.get_by_role("button", name="Process again").click(timeout=120_000)
    wait_for(lambda: session.base_skel is not None, ready_deadline(), "the demo to show")
    wait_for(lambda: session.problem is None, 30, "the problem to go")
    assert (dataset / "demos" / BROKEN / "derived" / "perception.json").is_file()
    assert page.get_by_text("cannot be shown").count() == 0
    assert session.layers._rope.visible and session.layers._crossing_nodes is not None
    wait_for(lambda: _red_pixels(page) > 150, 120, "the processed demo's rope", poll=10.0)


def test_perception_warnings_read_whole(app) -> None:
    running, page, session, _ = app
    _open(session, "demo_000")
    page.get_by_text(LONG_WARNING).first.wait_for(timeout=30_000)
    assert LONG_WARNING in page.locator("body").inner_text()


def test_step_keys_do_not_turn_the_camera(app) -> None:
    running, page, session, _ = app
    _open(session, "demo_000")
    wait_for(lambda: camera_reported(session), 60, "the camera")
    session.panels.scrub.set_frame(0)
    time.sleep(1.0)
    before = (np.asarray(session.client.camera.position), np.asarray(session.client.camera.wxyz))
    page.mouse.click(60, 760)  # focus the 3D view
    for _ in range(5):
        page.keyboard.press("ArrowRight")
        time.sleep(0.3)
    wait_for(lambda: session.frame == 5, 30, "five steps")
    page.keyboard.press("ArrowLeft")
    wait_for(lambda: session.frame == 4, 30, "a step back")
    time.sleep(1.5)  # the browser reports its camera when it moves
    pos, wxyz = np.asarray(session.client.camera.position), np.asarray(session.client.camera.wxyz)
    assert np.allclose(pos, before[0], atol=1e-4), (before[0], pos)
    assert min(np.abs(wxyz - before[1]).max(), np.abs(wxyz + before[1]).max()) < 1e-4
    # The camera keys viser documents still turn it: ArrowUp is not a step key.
    page.keyboard.down("ArrowUp")
    time.sleep(0.6)
    page.keyboard.up("ArrowUp")
    wait_for(
        lambda: not np.allclose(np.asarray(session.client.camera.position), pos, atol=1e-3),
        30,
        "ArrowUp to orbit the camera",
    )
    with contextlib.suppress(Exception):
        session._look_at(np.zeros(3))
