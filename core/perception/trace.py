"""`trace_mask`: the 2D part of perception on any binary rope mask from any camera.

mask -> cleaned mask -> skeleton graph -> junction pairing -> ordered (M, 2) pixel paths (x, y),
one per rope (or per rope piece when a rope leaves the image and comes back).
"""

from __future__ import annotations

import numpy as np

from core.perception.centerline import clean_mask, mask_graph
from core.perception.crossings import find_junctions
from core.perception.errors import PerceptionError
from core.perception.ordering import TracedPath, order_paths


def trace_mask_detailed(
    mask: np.ndarray, depth: np.ndarray | None = None
) -> tuple[list[TracedPath], dict]:
    """Like `trace_mask`, but returns the TracedPath objects and the junctions/width found."""
    m = np.asarray(mask)
    if m.ndim == 3:
        m = m[..., 0]
    if m.ndim != 2:
        raise PerceptionError("trace_mask", f"mask must be (H, W), got shape {np.shape(mask)}")
    if not np.any(m):
        raise PerceptionError("trace_mask", "mask is empty: no rope pixel is set")
    clean, width = clean_mask(m)
    if not clean.any():
        raise PerceptionError(
            "trace_mask", f"mask holds only specks (rope width ~{width:.1f} px): nothing to trace"
        )
    g = mask_graph(clean, width)
    branch_value = None
    scale = 1.0
    if depth is not None:
        d = np.asarray(depth, dtype=np.float64)
        if d.shape != m.shape:
            raise PerceptionError("trace_mask", f"depth shape {d.shape} != mask shape {m.shape}")
        valid = d[clean & (d > 0)]
        if valid.size:
            scale = max(float(np.median(np.abs(valid - np.median(valid)))) * 3.0, 1e-6)

            def branch_value(pts: np.ndarray) -> float:
                seg = pts[: max(int(2.5 * width), 2)]
                xy = np.rint(seg).astype(int)
                vals = d[np.clip(xy[:, 1], 0, d.shape[0] - 1), np.clip(xy[:, 0], 0, d.shape[1] - 1)]
                vals = vals[vals > 0]
                return float(np.median(vals)) if vals.size else float("nan")

    junctions = find_junctions(g, width, branch_value=branch_value, value_scale=scale)
    paths = order_paths(g, junctions, width)
    # smoothing near the border can push an end a pixel past the image: keep paths on it
    h, w = m.shape
    for p in paths:
        p.pts = np.column_stack((np.clip(p.pts[:, 0], 0, w - 1), np.clip(p.pts[:, 1], 0, h - 1)))
    paths.sort(key=lambda p: -p.length)
    return paths, {"width": width, "junctions": junctions, "graph": g}


def trace_mask(mask: np.ndarray, depth: np.ndarray | None = None) -> list[np.ndarray]:
    """Ordered centerline paths of the ropes in a binary mask: a list of (M, 2) float (x, y).

    Handles several ropes in one mask (one path each, crossings followed straight through),
    loops, ends at the image border, ropes side by side, and holes or ragged edges. A closed
    ring comes back with its first point repeated at the end. `depth` (H, W, metres or any
    unit, 0 = none) is optional: at junctions a strand is not continued across a depth jump.
    Raises PerceptionError for an empty mask.
    """
    paths, _ = trace_mask_detailed(mask, depth)
    return [p.pts for p in paths]
