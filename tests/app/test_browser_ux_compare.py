"""After "Train sample policies" the new runs are the ones shown (issue 14 item 8), checked in
headless Chromium: the dropdowns name them and their chunk series are computed unasked."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from browser_ready import ready_deadline, wait_for, wait_tab_ready
from chromium import launch, require_chromium

pytestmark = pytest.mark.browser

VIEW = {"width": 1280, "height": 800}


def _dropdown_value(page, label: str) -> str:
    row = f'//label[text()="{label}"]/ancestor::div[contains(@class,"mantine-Flex-root")][1]'
    return page.locator(f"xpath={row}//input").first.input_value()


def test_trained_sample_runs_are_selected(
    compare_template: Path, launched, tmp_path: Path, monkeypatch
) -> None:
    require_chromium()
    from playwright.sync_api import sync_playwright

    from app.server import compare

    monkeypatch.setattr(compare, "SAMPLE_STEPS", {"particles": 4, "vision": 2})
    dataset = tmp_path / "ds"
    shutil.copytree(compare_template, dataset, ignore=shutil.ignore_patterns("runs"))
    with launched(dataset) as running, sync_playwright() as p:
        browser = launch(p)
        try:
            page = browser.new_page(viewport=VIEW)
            session = wait_tab_ready(running, page)
            page.get_by_role("tab", name="Compare").click(timeout=60_000)
            page.get_by_role("button", name="Train sample policies").click(timeout=60_000)
            want = {"particles": "sample-particles", "vision": "sample-vision"}
            wait_for(
                lambda: {v: r for v, r in session.runs.items() if r} == want,
                3 * ready_deadline(),
                "the trained runs to be selected",
            )
            wait_for(
                lambda: all((s := session.series.get(v)) is not None and s.complete for v in want),
                2 * ready_deadline(),
                "both series, computed without a pick",
            )
            wait_for(
                lambda: (
                    _dropdown_value(page, "Particle run") == "sample-particles"
                    and _dropdown_value(page, "Vision run") == "sample-vision"
                ),
                60,
                "the dropdowns to show the new runs",
                poll=1.0,
            )
            page.locator("td", has_text="sample-vision").first.wait_for(timeout=60_000)
        finally:
            browser.close()
