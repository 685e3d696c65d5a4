"""The ACT HDF5 export: episode_<i>.hdf5 files as the original ACT code reads them."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from core.data.store import Dataset
from core.export.episodes import EpisodeData


def write_act_hdf5(
    ds: Dataset, root: Path, episodes: Iterator[EpisodeData]
) -> list[dict[str, Any]]:
    """episode_<i>.hdf5 as the original ACT reads them (qpos, qvel, images/<cam>, action)."""
    import h5py

    from core.data.video import read_mp4

    records = []
    for i, ep in enumerate(episodes):
        file = root / f"episode_{i}.hdf5"
        with h5py.File(file, "w") as f:
            f.attrs["sim"] = False
            f.attrs["compress"] = False
            f.attrs["fps"] = ds.fps
            f.attrs["demo_id"] = ep.demo_id
            f.attrs["rope_id"] = ep.rope_id
            f.attrs["split"] = ep.split
            rev = ep.record.get("revision")
            f.attrs["revision"] = -1 if rev is None else int(rev)
            obs = f.create_group("observations")
            obs.create_dataset("qpos", data=ep.state)
            qvel = (
                np.gradient(ep.state.astype(np.float64), ep.t, axis=0)
                if len(ep.t) > 1
                else (np.zeros_like(ep.state, dtype=np.float64))
            )
            obs.create_dataset("qvel", data=qvel.astype(np.float32))
            obs.create_dataset("particles", data=ep.particles)
            images = obs.create_group("images")
            for cam, path in ep.wrist.items():
                frames = read_mp4(path)
                images.create_dataset(
                    cam, data=frames, chunks=(1, *frames.shape[1:]), dtype=np.uint8
                )
            f.create_dataset("action", data=ep.action)
            f.create_dataset("t", data=ep.t)
        records.append({**ep.record, "episode_index": i, "file": file.name})
    return records
