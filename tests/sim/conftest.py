"""Shared fixtures for the rope-twin tests: one warm-up builds (and compiles) the kernels."""

from __future__ import annotations

import warnings

import numpy as np
import pytest


@pytest.fixture(scope="session")
def warm_sim():
    """Build one small RopeSim once so every later test starts with compiled kernels."""
    import warp as wp

    wp.config.quiet = True
    wp.config.log_level = wp.LOG_WARNING
    from core.data.rope_params import ROPE_PRESETS
    from core.sim.rope import RopeSim
    from core.sim.scenes import straight_layout

    params = ROPE_PRESETS["rope_a"].with_(n_particles=20)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = RopeSim(straight_layout(params), params, "cpu")
        sim.settle(1.0 / 30.0)
    return sim


@pytest.fixture(scope="session")
def rope_a():
    from core.data.rope_params import ROPE_PRESETS

    return ROPE_PRESETS["rope_a"].with_(n_particles=40)


def rope_length(p: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(p, dtype=np.float64), axis=0), axis=1).sum())
