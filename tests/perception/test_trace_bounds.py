"""trace_mask keeps every path point on the image (a fuzz finding: an end 1.2 px above it)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from core.perception import trace_mask

DATA = Path(__file__).parent / "data"


def test_paths_stay_inside_the_image_near_the_border() -> None:
    mask = cv2.imread(str(DATA / "border_overshoot_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    h, w = mask.shape
    paths = trace_mask(mask)
    assert paths
    for p in paths:
        assert np.isfinite(p).all()
        assert p[:, 0].min() >= 0 and p[:, 0].max() <= w - 1
        assert p[:, 1].min() >= 0 and p[:, 1].max() <= h - 1
