"""Crossings of strands pressed together, from height: in a settled tight knot (a figure-eight)
the strands' footprints merge seen from above, so thinning still finds a junction at each
crossing but the straightest local continuation pairs the wrong branches there. The rope top
does not merge: cells standing well above one rope diameter are strands lying on strands, one
blob per crossing. At the junctions on such blobs the branch pairings are chosen together, by a
global search: the walk must be one open rope, and of those the smoothest wins.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np
from scipy import ndimage


@dataclass
class UpperBlob:
    """One connected piece of the upper layer: a crossing seen from its height."""

    centre: np.ndarray  # (x, y) raster
    axis: np.ndarray  # unit (x, y): the long axis, along the upper strand
    area: int


def upper_blobs(
    mask: np.ndarray, height_max: np.ndarray, diameter_m: float, width: float, thr: float = 1.5
) -> tuple[list[UpperBlob], np.ndarray]:
    """Blobs of cells whose top stands more than `thr` rope diameters off the table, and
    their label image (0 = none; label k is blob k - 1).

    `height_max`: top height per cell (m, NaN where unseen); `diameter_m`: the resting rope's
    top height (about one diameter). Blobs smaller than a quarter rope width squared are noise."""
    import cv2

    t = thr * diameter_m
    # an unseen cell (NaN) counts as a 0 m top: above t only when t < 0
    h = height_max if t >= 0 else np.nan_to_num(height_max, nan=0.0)
    raw = (mask & (h > t)).view(np.uint8)
    top = cv2.morphologyEx(raw, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8), borderValue=0)
    lab = cv2.connectedComponents(top, connectivity=8)[1]
    out: list[UpperBlob] = []
    keep = np.zeros_like(lab)
    for k, sl in enumerate(ndimage.find_objects(lab), start=1):
        if sl is None:
            continue
        yy, xx = np.nonzero(lab[sl] == k)
        if len(xx) < max(6.0, 0.25 * width * width):
            continue
        xy = np.column_stack([xx + sl[1].start, yy + sl[0].start]).astype(float)
        c = xy.mean(0)
        w, v = np.linalg.eigh(np.cov((xy - c).T) if len(xy) > 2 else np.eye(2))
        out.append(UpperBlob(centre=c, axis=v[:, int(np.argmax(w))], area=len(xx)))
        keep[sl][lab[sl] == k] = len(out)
    return out, keep


def on_stacked(labels: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Whether each raster point (x, y) lies on an upper blob (`labels` from upper_blobs)."""
    xy = np.rint(np.asarray(pts)).astype(int).reshape(-1, 2)
    h, w = labels.shape
    xs, ys = np.clip(xy[:, 0], 0, w - 1), np.clip(xy[:, 1], 0, h - 1)
    return labels[ys, xs] > 0


def stacked_fraction(labels: np.ndarray, pts: np.ndarray) -> float:
    """Fraction of raster points (x, y) that lie on an upper blob (`labels` from upper_blobs)."""
    if len(pts) == 0:
        return 0.0
    return float(on_stacked(labels, pts).mean())


def pair_by_bending(
    g, junctions: dict, blobs: list[UpperBlob], width: float, max_combos: int = 729
) -> list | None:
    """Re-pair the 4-way crossing junctions that sit on an upper blob, jointly: among all
    combinations of their branch matchings whose walk is one open path (no ring split off),
    take the one with the least total bending (sum of squared turning angles of the smoothed
    path). Sets those junctions' `pairs`; returns the one-path walk, or None (pairings left as
    they were) when no combination gives one open path or there are too many to try."""
    from core.perception.crossings import matchings
    from core.perception.lift import smooth_path
    from core.perception.ordering import order_paths

    nodes = []
    for node, j in junctions.items():
        # paired as a crossing or as strands bridged side by side (`Junction.bridged`)
        if not (j.kind == "crossing" or (j.bridged and not j.contact)) or len(j.branches) != 4:
            continue
        if not blobs or j.upper is not None:
            continue
        if j.fixed:  # paired from the footprint's shape (a merged stretch)
            continue
        if min(float(np.linalg.norm(j.pos - b.centre)) for b in blobs) <= 1.5 * width:
            nodes.append(node)
    if not nodes or 3 ** len(nodes) > max_combos:
        return None
    saved = {n: list(junctions[n].pairs) for n in nodes}
    per = [matchings(list(range(4))) for _ in nodes]
    best = None
    for c in product(*[range(len(p)) for p in per]):
        for n, lst, i in zip(nodes, per, c, strict=True):
            junctions[n].pairs = list(lst[i])
        paths = order_paths(g, junctions, width)
        if len(paths) != 1 or paths[0].closed:
            continue
        xy = smooth_path(paths[0].pts, sigma=width)
        t = np.diff(xy, axis=0)
        ang = np.arctan2(t[:, 1], t[:, 0])
        turn = float(np.sum(np.abs(np.angle(np.exp(1j * np.diff(ang)))) ** 2))
        if best is None or turn < best[0]:
            best = (turn, c, paths)
    if best is not None:
        for n, lst, i in zip(nodes, per, best[1], strict=True):
            junctions[n].pairs = list(lst[i])
        return best[2]
    for n in nodes:
        junctions[n].pairs = saved[n]
    return None
