"""The Rope and Drift tabs in headless Chromium, on a tiny synthetic demo that has everything a
rig observes (wrist cameras with calibration, a later snapshot, world truth), processed.

What a person sees: the wrist camera's frame with the twin drawn over it follows the timeline,
the drift numbers and the demos-by-drift table, the later snapshot's rope in the scene; the
Rope tab lists the parameter versions, fits a new one (progress, objective plot) and switches.
"""

from __future__ import annotations

import io
import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from browser_kit import wait_for as _wait
from chromium import launch, require_chromium
from test_browser import VIEW, _pick

pytestmark = pytest.mark.browser

TINY = dict(
    snapshot_size=(320, 240), n_views=3, wrist_size=(64, 64), duration_scale=0.45,
    settle_seconds=0.3,
)  # fmt: skip


@pytest.fixture(scope="module")
def observed(tmp_path_factory) -> Path:
    from core.pipeline import process_dataset
    from core.synth.generate import generate_dataset

    out = tmp_path_factory.mktemp("fidelity-ui") / "tiny"
    ds = generate_dataset(out, "sample", n_demos=1, progress=False, **TINY)
    (outcome,) = process_dataset(ds, progress=False).values()
    assert outcome.ok, outcome.traceback
    return out


@pytest.fixture(scope="module")
def page_and_session(observed: Path, launched, tmp_path_factory):
    require_chromium()
    from playwright.sync_api import sync_playwright

    dataset = tmp_path_factory.mktemp("fidelity-serve") / "ds"
    shutil.copytree(observed, dataset)
    with sync_playwright() as p, launched(dataset) as running:
        browser = launch(p)
        page = browser.new_page(viewport=VIEW)
        page.goto(running.viser_url)
        (session,) = running.viewer.wait_for_tabs(1, timeout=60)
        _wait(lambda: session.demo_id is not None and session.playback is not None, 120, "demo")
        page.get_by_text("ropetwin inspector").wait_for(timeout=240_000)  # software WebGL
        yield page, session, dataset
        browser.close()


def _tab(page, name: str) -> None:
    """Open a panel tab (the software-rendered page can be slow to take a click under load)."""
    for attempt in range(3):
        try:
            page.get_by_role("tab", name=name).first.click(no_wait_after=True, timeout=60_000)
            time.sleep(0.5)
            return
        except Exception:
            if attempt == 2:
                raise


def _wrist_img(imgs):
    """The first visible raster image of the Drift tab (the wrist camera), or None yet."""
    for k in range(imgs.count()):
        img = imgs.nth(k)
        src = img.get_attribute("src") or ""
        if not src.startswith("data:image/svg"):
            return img
    return None


def _reddish(png: bytes) -> int:
    """Pixels of the twin's overlay (red, or yellow where it meets the seen rope's green)."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, b = img[..., 0], img[..., 2]
    return int(((r > 150) & (b < 110) & (r - b > 90)).sum())


def test_drift_view_shows_the_wrist_camera_with_the_twin_over_it(page_and_session) -> None:
    page, session, _ = page_and_session
    _tab(page, "Drift")
    page.get_by_text("wrist left at frame 0").wait_for(timeout=120_000)
    # at a frame where the twin's rope is in view of the left camera (drift.json says so)
    doc = session.service.drift(session.demo_id)
    ious = doc["wrist"]["cameras"]["left"]["iou"]
    f = max((i for i, v in enumerate(ious) if v is not None), key=lambda i: ious[i])
    session.show_frame(f)
    page.get_by_text(f"wrist left at frame {f}").wait_for(timeout=120_000)
    imgs = page.locator("img:visible")  # the panel's images (viser's logo is hidden)
    _wait(lambda: _wrist_img(imgs) is not None, 120, "the wrist image in the Drift tab")
    shot = _wrist_img(imgs).screenshot()
    # the twin's rope (red), or where it agrees with the seen rope (yellow), is drawn over it
    assert _reddish(shot) > 5, "no twin drawn over the wrist image"
    assert page.get_by_text("twin vs truth").first.is_visible()
    # the image follows the timeline
    t = session.n_frames // 2
    session.show_frame(t)
    page.get_by_text(f"wrist left at frame {t}").wait_for(timeout=120_000)
    page.get_by_text(f"frame {t} · twin vs truth").wait_for(timeout=90_000)
    # the demos sorted by drift list this demo with its truth drift
    assert (
        page.get_by_text(f"{session.demo_id} ·").first.is_visible()
        or page.get_by_text(session.demo_id).first.is_visible()
    )


def test_later_snapshot_rope_is_drawn_beside_the_twin_at_its_frame(page_and_session) -> None:
    page, session, _ = page_and_session
    from core.data.later_snapshots import later_snapshot_frames

    frames = later_snapshot_frames(session.service.demo(session.demo_id).path)
    assert frames
    f = min(frames[0], session.n_frames - 1)
    time.sleep(0.3)  # the cursor redraws at most 5 times a second
    session.show_frame(f)
    page.get_by_text(f"later snapshot at frame {frames[0]} (green points)").wait_for(timeout=90_000)


def test_rope_tab_fits_and_switches_versions(page_and_session) -> None:
    page, session, dataset = page_and_session
    _tab(page, "Rope")
    page.get_by_text("rope rope_a: version 0 is current").first.wait_for(timeout=90_000)
    row = '//label[text()="Fit budget"]/ancestor::div[contains(@class,"mantine-Flex-root")][1]'
    budget = page.locator(f"xpath={row}//input").first
    budget.fill("7")
    budget.press("Tab")
    _wait(lambda: int(session.panels.rope.budget.value) == 7, 30, "the budget to reach the server")
    page.get_by_role("button", name="Fit rope parameters").click()
    page.get_by_text("fitted: version 1 current").wait_for(timeout=600_000)
    doc = json.loads((dataset / "dataset.json").read_text())
    assert doc["rope_versions"] == {"rope_a": 1}
    page.get_by_text("rope rope_a: version 1 is current").first.wait_for(timeout=90_000)
    assert session.panels.rope.plot.visible  # the objective plot
    assert (dataset / "ropes" / "rope_a" / "000001.json").exists()
    # switch back to the nominal parameters from the version dropdown
    session.panels.rope.refresh()
    label = next(k for k, n in session.panels.rope._labels.items() if n == 0)
    _pick(page, "Version", label)
    _wait(
        lambda: json.loads((dataset / "dataset.json").read_text())["rope_versions"]["rope_a"] == 0,
        30,
        "version 0 current",
    )
    page.get_by_text("rope rope_a: version 0 is current").first.wait_for(timeout=90_000)
