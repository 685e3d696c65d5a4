"""Debian's Chromium for the browser tests: where it is and the flags it runs with (headless,
offline: no QUIC, no background or component updates, no sync)."""

from __future__ import annotations

from pathlib import Path

import pytest

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def require_chromium() -> None:
    """Skip the calling test where Debian's chromium is not installed."""
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium)")


def launch(playwright):
    """A headless Chromium browser of `playwright` (sync API), with the flags above."""
    return playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS)
