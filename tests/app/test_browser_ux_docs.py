"""The REST docs pages work with no network (issue 14 item 3): Swagger UI at /docs and ReDoc
at /redoc load their scripts from the inspector itself, checked in headless Chromium with
every request off this machine refused."""

from __future__ import annotations

from pathlib import Path
from urllib.parse import urlparse

import pytest
from chromium import launch, require_chromium

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def offline_page(template_dataset: Path, launched, tmp_path_factory):
    """A page on the inspector's REST server; requests to any other host are aborted (and
    recorded), as on a machine without internet."""
    import shutil

    require_chromium()
    from playwright.sync_api import sync_playwright

    dataset = tmp_path_factory.mktemp("docs") / "ds"
    shutil.copytree(template_dataset, dataset)
    with launched(dataset) as running, sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page()
        refused: list[str] = []

        def route(r) -> None:
            if urlparse(r.request.url).hostname in ("127.0.0.1", "localhost"):
                r.continue_()
            else:
                refused.append((r.request.resource_type, r.request.url))
                r.abort()

        page.route("**/*", route)
        try:
            yield running, page, refused
        finally:
            browser.close()


def test_swagger_ui_renders_the_operations_offline(offline_page) -> None:
    running, page, refused = offline_page
    page.goto(f"{running.api_url}/docs")
    page.locator(".opblock").first.wait_for(timeout=120_000)
    paths = page.locator(".opblock-summary-path").all_inner_texts()
    assert "/api/demos" in [p.replace("\u200b", "") for p in paths], paths
    assert page.get_by_text("ropetwin inspector").first.is_visible()
    assert not refused, refused  # nothing asked of a CDN


def test_redoc_renders_the_operations_offline(offline_page) -> None:
    running, page, refused = offline_page
    page.goto(f"{running.api_url}/redoc")
    page.get_by_text("/api/demos/{demo_id}/corrections").first.wait_for(
        timeout=120_000, state="attached"
    )
    assert page.locator("h1", has_text="ropetwin inspector").count() >= 1
    # ReDoc's own "by Redocly" footer logo is an image on its CDN: the page does not need it
    assert [url for kind, url in refused if kind != "image"] == [], refused
