"""Fixtures for the core.data tests."""

from __future__ import annotations

from pathlib import Path

import pytest
from data_helpers import build_dataset

from core.data.store import Dataset


@pytest.fixture
def tiny_dataset(tmp_path: Path) -> Dataset:
    return build_dataset(tmp_path / "ds")
