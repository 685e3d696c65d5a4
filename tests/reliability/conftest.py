"""Fixtures for the reliability tests: a small dataset built once, copied per test."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from reliability_helpers import build_dataset  # noqa: E402


@pytest.fixture(scope="session")
def template_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("reltemplate") / "ds")


@pytest.fixture
def dataset(template_dataset: Path, tmp_path: Path) -> Path:
    """A fresh copy per test (tests write revisions, exports, or break files)."""
    out = tmp_path / "ds"
    shutil.copytree(template_dataset, out)
    return out
