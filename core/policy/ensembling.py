"""ACT temporal ensembling: the action for step t averages every chunk that covers t.

Weights exp(-m * i) with i = 0 for the oldest prediction (m = 0.01 as in ACT), normalised; the
quaternions of each arm are renormalised after averaging.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class TemporalEnsembler:
    """Feed the chunk predicted at each step; get the ensembled action for that step."""

    def __init__(self, chunk_size: int, m: float = 0.01, quat_slices=((3, 7), (11, 15))) -> None:
        if chunk_size < 1:
            raise ValueError("chunk_size must be >= 1")
        self.chunk_size = chunk_size
        self.m = m
        self.quat_slices = tuple(quat_slices)
        self.reset()

    def reset(self) -> None:
        self.t = 0
        self._chunks: deque[tuple[int, np.ndarray]] = deque(maxlen=self.chunk_size)

    def update(self, chunk: np.ndarray) -> np.ndarray:
        """chunk: (k, D) predicted at the current step. Returns the (D,) action to execute."""
        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[0] != self.chunk_size:
            raise ValueError(f"chunk must be ({self.chunk_size}, D), got {chunk.shape}")
        self._chunks.append((self.t, chunk))
        candidates = np.stack([c[self.t - s] for s, c in self._chunks])  # oldest first
        w = np.exp(-self.m * np.arange(len(candidates)))
        action = (w[:, None] * candidates).sum(axis=0) / w.sum()
        for a, b in self.quat_slices:
            if b <= action.shape[0]:
                n = np.linalg.norm(action[a:b])
                if n > 0:
                    action[a:b] /= n
        self.t += 1
        return action
