"""Lift the ordered 2D path to 3D: centre height = rope top - radius, except where hidden.

Where the lower strand passes under another, the visible top belongs to the upper strand; the
lower strand keeps its own height there, interpolated along its arc length from both sides.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from core.data.polyline import cumulative_arc_length
from core.perception.centerline import PlaneFrame, Raster


def smooth_path(xy: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing of a pixel path along its index (ends pinned), removing staircases."""
    if len(xy) < 5 or sigma <= 0:
        return xy.copy()
    out = ndimage.gaussian_filter1d(xy, sigma, axis=0, mode="nearest")
    out[0], out[-1] = xy[0], xy[-1]
    return out


def lift_path(
    raster: Raster,
    frame: PlaneFrame,
    xy: np.ndarray,
    hidden: np.ndarray,
    radius: float,
    smooth: float = 3.0,
    resting: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """World (M, 3) centerline for raster path `xy`; `hidden` marks lower-strand points.

    `resting` marks hidden points known to lie on the table (the lower of two strands stacked
    along a stretch, whose neighbours on both sides climb other strands): they get one radius.
    Returns the points and the centre heights above the table (M,).
    """
    top = raster.height_at(xy, radius=1)
    z = top - radius
    bad = hidden | ~np.isfinite(z)
    s = cumulative_arc_length(xy)
    if np.all(bad):
        z = np.full(len(xy), radius)
    elif np.any(bad):
        z = z.copy()
        z[bad] = np.interp(s[bad], s[~bad], z[~bad])
    if resting is not None:
        z[resting & bad] = radius
    z = ndimage.median_filter(z, size=5, mode="nearest")
    z = ndimage.gaussian_filter1d(z, smooth, mode="nearest")
    z = np.maximum(z, 0.5 * radius)
    uv = raster.to_uv(xy)
    pts = frame.to_world(np.column_stack([uv, z]))
    return pts, z
