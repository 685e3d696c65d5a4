"""Conventions every part of ropetwin shares: the frame rate, the action shift, chunk length, ids.

Each lives here once and everything else imports it (docs/ARCHITECTURE.md "Conventions").
"""

from __future__ import annotations

import re

import numpy as np

FPS = 30
"""Demo rate (Hz): teleop poses, playbacks, wrist video and policies all run at 30 frames/s."""

DEFAULT_CHUNK_SIZE = 20
"""Action chunk length k of a new ACT run; a loaded run's own `ACTConfig.chunk_size` wins."""

DEMO_ID_PATTERN = re.compile(r"^(?!.*\.\.)[A-Za-z0-9_][A-Za-z0-9_.-]{0,127}$")
"""The one rule for demo ids (and the other names used as folder or file names: splits, runs,
wrist cameras, ground-truth files): 1-128 characters of [A-Za-z0-9_.-], not starting with '.'
(hidden and temp folders such as `.tmp-*`) or '-' (read as an option), never containing '..'.

A leading '_' is allowed. The store has always accepted it, so datasets written so far may hold
such demos and narrowing the rule would strand them; it is harmless as a folder name (the
service's stricter copy, which also rejected '_', was only ever applied to run names).
"""


def validate_demo_id(demo_id: str) -> str:
    """Return `demo_id` if it follows DEMO_ID_PATTERN (a safe folder name), else ValueError."""
    if not isinstance(demo_id, str) or not DEMO_ID_PATTERN.match(demo_id):
        raise ValueError(
            f"invalid demo id {demo_id!r}: use 1-128 characters of [A-Za-z0-9_.-], "
            "not starting with '.' or '-', no '..'"
        )
    return demo_id


def is_valid_name(name: object) -> bool:
    """Whether `name` follows DEMO_ID_PATTERN (for names that are checked, not raised on)."""
    return isinstance(name, str) and bool(DEMO_ID_PATTERN.match(name))


def actions_from_poses(poses: np.ndarray) -> np.ndarray:
    """(T, 16) ALOHA-style actions of (T, 16) poses: action[t] = poses[t + 1], the last repeated.

    The proprio at frame t is poses[t], so the action is where the grippers go next.
    """
    poses = np.asarray(poses)
    return np.concatenate([poses[1:], poses[-1:]], axis=0)
