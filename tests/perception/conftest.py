"""Shared fixtures: synthetic snapshots rendered once per session with core.synth."""

from __future__ import annotations

import numpy as np
import pytest
from perception_helpers import imperfect_masks, render_layout


@pytest.fixture(scope="session")
def layouts():
    from core.synth.knots import make_layout

    return {
        "overhand": make_layout("overhand", 0.8, 0.005, np.random.default_rng(0)),
        "loop": make_layout("loop", 0.8, 0.005, np.random.default_rng(1)),
        "s_curve": make_layout("s_curve", 0.7, 0.005, np.random.default_rng(3)),
    }


@pytest.fixture(scope="session")
def snapshots(tmp_path_factory, layouts):
    tmp = tmp_path_factory.mktemp("snapshots")
    return {k: render_layout(tmp, k, lay) for k, lay in layouts.items()}


@pytest.fixture(scope="session")
def spoilt_mask_snapshots(tmp_path_factory, snapshots):
    """The same snapshots with imperfect masks (see imperfect_masks)."""
    tmp = tmp_path_factory.mktemp("spoilt")
    return {k: imperfect_masks(d, tmp / k, seed=i) for i, (k, d) in enumerate(snapshots.items())}
