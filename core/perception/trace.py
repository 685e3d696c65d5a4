"""`trace_mask`: the 2D part of perception on any binary rope mask from any camera.

mask -> cleaned mask -> skeleton graph -> junction pairing -> ordered (M, 2) pixel paths (x, y),
one per rope (or per rope piece when a rope leaves the image and comes back). The work runs on
the rope's bounding box, and ropes wider than 16 px are thinned on a grid pooled to ~8 px per
rope width (the skeleton's topology needs no more; thinning cost grows with width and area).
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from core.perception.centerline import clean_mask, distance_px, local_width, mask_graph
from core.perception.crossings import find_junctions
from core.perception.errors import PerceptionError
from core.perception.lift import smooth_path
from core.perception.ordering import TracedPath, order_paths


def _pool_factor(width: float) -> int:
    """Thin at a coarser grid where the rope is wide: about 8 px across is plenty for the
    skeleton's topology, and thinning costs grow with width and pixel count."""
    return int(np.clip(width // 8, 1, 6))


def _min_pool(m: np.ndarray, s: int) -> np.ndarray:
    """Block minimum (a block is rope only if all its pixels are): gaps between ropes stay."""
    h, w = m.shape
    H, W = -(-h // s) * s, -(-w // s) * s
    p = np.zeros((H, W), bool)
    p[:h, :w] = m
    return p.reshape(H // s, s, W // s, s).all(axis=(1, 3))


def _to_image(g, junctions: dict, scale: int, offset: np.ndarray) -> None:
    """Move a graph and its junctions from the pooled, cropped grid to image pixels."""
    k = (scale - 1) / 2.0
    for n, pos in g.nodes.items():
        g.nodes[n] = pos * scale + k + offset
    for e in g.edges.values():
        e.pts = e.pts * scale + k + offset
    for j in junctions.values():
        j.pos = j.pos * scale + k + offset


def trace_mask_detailed(
    mask: np.ndarray, depth: np.ndarray | None = None
) -> tuple[list[TracedPath], dict]:
    """Like `trace_mask`, but returns the TracedPath objects and the junctions/width found,
    plus the CPU time per stage (ms). Graph, junctions and width are in image pixels."""
    clock = _StageClock()
    m = np.asarray(mask)
    if m.ndim == 3:
        m = m[..., 0]
    if m.ndim != 2:
        raise PerceptionError("trace_mask", f"mask must be (H, W), got shape {np.shape(mask)}")
    m = m != 0
    bx, by, bw, bh = cv2.boundingRect(m.view(np.uint8))
    if bw == 0:
        raise PerceptionError("trace_mask", "mask is empty: no rope pixel is set")
    h, w = m.shape
    # work on the rope's bounding box (2 px of background kept round it where there is room)
    y0, y1 = max(by - 2, 0), min(by + bh + 2, h)
    x0, x1 = max(bx - 2, 0), min(bx + bw + 2, w)
    offset = np.array([x0, y0], float)
    crop = m[y0:y1, x0:x1]
    clean, width = clean_mask(crop)
    if not clean.any():
        raise PerceptionError(
            "trace_mask", f"mask holds only specks (rope width ~{width:.1f} px): nothing to trace"
        )
    clock.lap("clean")
    scale = _pool_factor(width)
    grid = _min_pool(clean, scale) if scale > 1 else clean
    gw = width / scale
    dt = distance_px(grid)
    g = mask_graph(grid, gw, dt)
    clock.lap("skeleton")
    branch_value = None
    vscale = 1.0
    if depth is not None:
        d = np.asarray(depth, dtype=np.float64)
        if d.shape != m.shape:
            raise PerceptionError("trace_mask", f"depth shape {d.shape} != mask shape {m.shape}")
        d = d[y0:y1, x0:x1]
        if scale > 1:
            d = d[scale // 2 :: scale, scale // 2 :: scale][: grid.shape[0], : grid.shape[1]]
        valid = d[grid & (d > 0)]
        if valid.size:
            vscale = max(float(np.median(np.abs(valid - np.median(valid)))) * 3.0, 1e-6)

            def branch_value(pts: np.ndarray) -> float:
                seg = pts[: max(int(2.5 * gw), 2)]
                xy = np.rint(seg).astype(int)
                vals = d[np.clip(xy[:, 1], 0, d.shape[0] - 1), np.clip(xy[:, 0], 0, d.shape[1] - 1)]
                vals = vals[vals > 0]
                return float(np.median(vals)) if vals.size else float("nan")

    junctions = find_junctions(
        g,
        gw,
        branch_value=branch_value,
        value_scale=vscale,
        local_width=lambda pts: local_width(dt, pts),
    )
    clock.lap("crossings")
    paths = order_paths(g, junctions, gw)
    # smoothing near the border can push an end a pixel past the image: keep paths on it
    k = (scale - 1) / 2.0
    for p in paths:
        # a pooled skeleton steps in whole coarse pixels: smooth the staircase away
        q = (smooth_path(p.pts, 1.0) if scale > 1 else p.pts) * scale + k + offset
        p.pts = np.column_stack((np.clip(q[:, 0], 0, w - 1), np.clip(q[:, 1], 0, h - 1)))
    paths.sort(key=lambda p: -p.length)
    _to_image(g, junctions, scale, offset)
    clock.lap("ordering")
    info = {"width": width, "junctions": junctions, "graph": g, "scale": scale}
    info["timings_ms"] = clock.ms
    return paths, info


class _StageClock:
    """Process CPU time per stage, ms (what one core spends, whatever else runs)."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t = time.process_time()

    def lap(self, name: str) -> None:
        now = time.process_time()
        self.ms[name] = round(1000.0 * (now - self._t), 3)
        self._t = now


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
