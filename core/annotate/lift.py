"""Lift each crossing's over strand above its under strand, so the sim starts in that topology."""

from __future__ import annotations

from typing import Any

import numpy as np

from core.data.polyline import cumulative_arc_length


def lift_over_strands(
    nodes: np.ndarray, crossings: list[dict[str, Any]], radius: float, window: float = 0.03
) -> np.ndarray:
    """Make every crossing's over strand lie on top of its under strand before settling.

    After a flip the stored heights still say the other strand is higher; the sim keeps
    whatever topology it starts with, so the over strand is raised (smooth bump, `window`
    metres of arc length either side) to one diameter above the under strand.
    """
    out = np.asarray(nodes, dtype=np.float64).copy()
    if not crossings or len(out) < 2:
        return out
    cum = cumulative_arc_length(out)
    total = max(cum[-1], 1e-12)
    for c in crossings:
        z_over = np.interp(c["s_over"] * total, cum, out[:, 2])
        z_under = np.interp(c["s_under"] * total, cum, out[:, 2])
        want = z_under + 2.0 * radius
        if z_over >= want - 1e-4:
            continue
        d = np.abs(cum - c["s_over"] * total)
        bump = np.clip(1.0 - d / window, 0.0, 1.0)
        bump = bump * bump * (3 - 2 * bump)  # smoothstep
        out[:, 2] += (want - z_over) * bump
    return out
