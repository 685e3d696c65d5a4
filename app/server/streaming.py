"""A playback on its way to the tabs: the frames of a rebuild simulated so far, handed on as its
job's `partial` (core.sim.playback's `on_frames`), so a tab shows them before the rest is done.

`PartialGate` keeps it cheap: core hands frames over every 10 frames, the gate lets one through
at most every `PARTIAL_EVERY_S`; the rebuild's last hand-over is the finished playback itself.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from core.sim.playback import PlaybackResult

PARTIAL_EVERY_S = 0.1


@dataclass(frozen=True)
class PartialPlayback:
    """Frames 0..done-1 of revision `revision`'s playback of a demo of `total` frames."""

    demo_id: str
    revision: int | None
    playback: PlaybackResult
    total: int

    @property
    def done(self) -> int:
        return len(self.playback)

    @property
    def complete(self) -> bool:
        return self.done >= self.total


class PartialGate:
    """True at most once per `every` seconds (the first call at once)."""

    def __init__(self, every: float = PARTIAL_EVERY_S) -> None:
        self.every = every
        self._last = -float("inf")

    def open(self) -> bool:
        now = time.monotonic()
        if now - self._last < self.every:
            return False
        self._last = now
        return True
