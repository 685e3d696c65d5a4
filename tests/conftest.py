"""Fixtures every test folder shares: one headless Chromium per test module."""

from __future__ import annotations

import pytest
from chromium import launch, require_chromium


@pytest.fixture(scope="module")
def browser():
    """Debian's Chromium driven by Playwright (skips where it is not installed)."""
    require_chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()
