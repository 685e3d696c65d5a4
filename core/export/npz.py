"""The plain NPZ export: one <out>/episodes/<demo_id>.npz per demo."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from core.data.store import Dataset
from core.export.episodes import EpisodeData


def write_npz(ds: Dataset, root: Path, episodes: Iterator[EpisodeData]) -> list[dict[str, Any]]:
    """<out>/episodes/<demo_id>.npz: t, state, action, particles, wrist_<cam> (T,H,W,3)."""
    from core.data.video import read_mp4

    records = []
    (root / "episodes").mkdir()
    for i, ep in enumerate(episodes):
        arrays = {
            "t": ep.t,
            "state": ep.state,
            "action": ep.action,
            "particles": ep.particles,
        }
        for cam, path in ep.wrist.items():
            arrays[f"wrist_{cam}"] = read_mp4(path)
        file = root / "episodes" / f"{ep.demo_id}.npz"
        np.savez(file, **arrays)  # uncompressed: zlib on video frames costs ~4 s per demo
        records.append({**ep.record, "episode_index": i, "file": f"episodes/{file.name}"})
    return records
