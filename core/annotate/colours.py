"""The arc-length colour ramp a skeleton is drawn with, so a person sees which way it runs."""

from __future__ import annotations

import numpy as np


def arclength_colours(s: np.ndarray) -> np.ndarray:
    """Map arc-length fractions in [0, 1] to uint8 RGB on matplotlib's viridis."""
    from matplotlib import colormaps

    rgba = colormaps["viridis"](np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0), bytes=True)
    return np.ascontiguousarray(rgba[..., :3])
