"""Fixtures of the policy tests."""

from __future__ import annotations

import pytest
import torch
from policy_demos import make_demo


@pytest.fixture(autouse=True)
def _one_thread():
    """The CI cores are shared: one intra-op thread is far faster for these tiny models."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def tiny_demos():
    train = [make_demo(f"d{i}", "train", 40, i, ("left", "right")) for i in range(4)]
    val = [make_demo("v0", "val", 30, 100, ("left", "right"))]
    test = [make_demo(f"t{i}", "test", 30, 200 + i, ("left", "right")) for i in range(2)]
    return train, val, test
