"""A demo's simulated playback: derived/playback.npz, in PlaybackResult's format.

core.sim owns that format (`PlaybackResult.save/load`), so a demo's playback is read and written
here, not by the store. Nothing here imports warp or newton: exports and policies read
playbacks through this module cheaply.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from core.data.demo import Demo
from core.data.errors import NPZ_READ_ERRORS, DemoFormatError
from core.sim.playback import PlaybackResult

PLAYBACK_FILE = "playback.npz"


def playback_path(demo: Demo) -> Path:
    """derived/playback.npz of `demo` (it may not exist yet)."""
    return demo.derived_dir / PLAYBACK_FILE


def read_playback(demo: Demo) -> PlaybackResult | None:
    """The demo's derived PlaybackResult, or None before processing.

    An unreadable or inconsistent file is DemoFormatError naming it.
    """
    file = playback_path(demo)
    if not file.exists():
        return None
    try:
        return PlaybackResult.load(file)
    except DemoFormatError:
        raise
    except NPZ_READ_ERRORS as exc:
        raise DemoFormatError(file, f"not a readable playback: {exc}") from None


def read_playback_particles(demo: Demo) -> np.ndarray | None:
    """(T, N, 3) `particles` of derived/playback.npz, or None before processing.

    Exports and policies need only the rope, and this reads only that array: any .npz with a
    `particles` array is enough (the format's other arrays are the grippers').
    """
    file = playback_path(demo)
    if not file.exists():
        return None
    try:
        with np.load(file) as z:
            if "particles" not in z:
                raise DemoFormatError(file, "missing array 'particles'")
            return z["particles"]
    except NPZ_READ_ERRORS as exc:
        if isinstance(exc, DemoFormatError):
            raise
        raise DemoFormatError(file, f"not a readable NPZ file: {exc}") from None


def write_playback(demo: Demo, result: PlaybackResult) -> Path:
    """Write derived/playback.npz atomically; provenance is the caller's (core.pipeline)."""
    file = playback_path(demo)
    result.save(file)
    return file
