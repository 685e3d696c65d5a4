"""Distances between two ropes given as ordered points, and their over/under sequences.

Both ropes are resampled by arc length to the same count, so point i is the same fraction of
each rope's length; a rope perceived from the other end is matched reversed (whichever
direction is closer), since the ordering of a snapshot's rope is not known in advance.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np


def resample(points: np.ndarray, n: int) -> np.ndarray:
    """`n` points equally spaced in arc length along a polyline (ends kept)."""
    p = np.asarray(points, dtype=np.float64)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    t = np.linspace(0.0, s[-1], int(n))
    return np.stack([np.interp(t, s, p[:, k]) for k in range(p.shape[1])], axis=1)


def resample_trajectory(frames: np.ndarray, n: int) -> np.ndarray:
    """(T, M, 3) -> (T, n, 3): every frame resampled by arc length."""
    return np.stack([resample(f, n) for f in np.asarray(frames)])


@dataclass(frozen=True)
class RopeDistance:
    """Mean and max point distance [m] between two ropes, and whether one was reversed."""

    mean: float
    max: float
    reversed: bool

    def to_dict(self) -> dict[str, float | bool]:
        return {"mean_m": self.mean, "max_m": self.max, "reversed": self.reversed}


def rope_distance(a: np.ndarray, b: np.ndarray, n: int = 100, allow_reverse: bool = True):
    """Point-to-point distance of ropes `a` and `b` after resampling both to `n` points.

    With `allow_reverse`, `b` is also compared end to end flipped and the closer way is kept.
    """
    ra, rb = resample(a, n), resample(b, n)
    d = np.linalg.norm(ra - rb, axis=1)
    flipped = False
    if allow_reverse:
        dr = np.linalg.norm(ra - rb[::-1], axis=1)
        if dr.mean() < d.mean():
            d, flipped = dr, True
    return RopeDistance(float(d.mean()), float(d.max()), flipped)


def mean_distance_per_frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(T,) mean point distance of two trajectories (T, N, 3) of the same point count."""
    return np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1).mean(axis=-1)


def crossing_fractions(points: np.ndarray) -> list[tuple[float, float]]:
    """(s_over, s_under) arc-length fractions of every crossing of a rope seen from above."""
    from core.sim.geometry import crossings

    p = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)]) / max(float(seg.sum()), 1e-12)
    out = []
    for i, j, i_on_top in crossings(p):
        si, sj = 0.5 * (s[i] + s[i + 1]), 0.5 * (s[j] + s[j + 1])
        out.append((si, sj) if i_on_top else (sj, si))
    return out


def overunder_sequence(crossings: Iterable[tuple[float, float]]) -> str:
    """The crossings met walking the rope from its first end: "O" over, "U" under, in order."""
    passages = []
    for s_over, s_under in crossings:
        passages += [(float(s_over), "O"), (float(s_under), "U")]
    return "".join(c for _, c in sorted(passages))


def sequences_agree(seen: str, twin: str, reversed_: bool) -> bool:
    """Whether two over/under sequences are the same, `twin` read backwards when reversed."""
    return seen == (twin[::-1] if reversed_ else twin)
