"""The arc-length colour ramp a skeleton is drawn with, so a person sees which way it runs."""

from __future__ import annotations

import numpy as np

_RAMP = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float64
)


def arclength_colours(s: np.ndarray) -> np.ndarray:
    """Map arc-length fractions in [0, 1] to uint8 RGB on a viridis-like ramp."""
    s = np.clip(np.asarray(s, dtype=np.float64), 0.0, 1.0) * (len(_RAMP) - 1)
    i = np.minimum(s.astype(int), len(_RAMP) - 2)
    f = (s - i)[:, None]
    return ((1 - f) * _RAMP[i] + f * _RAMP[i + 1]).astype(np.uint8)
