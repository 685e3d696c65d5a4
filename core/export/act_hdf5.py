"""The ACT HDF5 export: episode_<i>.hdf5 files as the original ACT code reads them.

Stock ACT stacks every episode's qpos/action for its normalisation stats (`get_norm_stats`),
so all its episodes must have one length: `episode_length` pads each episode by holding its
last frame (qvel 0 there) and records the true length as the `true_length` attribute; longer
episodes are cut, with a manifest warning.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from core.data.store import Dataset
from core.export.episodes import EpisodeData


def hold_last(x: np.ndarray, length: int) -> np.ndarray:
    """`x` (T, ...) cut or padded to `length` along the first axis by repeating its last row."""
    if len(x) >= length:
        return x[:length]
    return np.concatenate([x, np.repeat(x[-1:], length - len(x), axis=0)])


def write_act_hdf5(
    ds: Dataset,
    root: Path,
    episodes: Iterator[EpisodeData],
    episode_length: int | None = None,
) -> list[dict[str, Any]]:
    """episode_<i>.hdf5 as the original ACT reads them (qpos, qvel, images/<cam>, action),
    each `episode_length` frames long when given (see the module docstring)."""
    import h5py

    from core.data.video import read_mp4

    records = []
    for i, ep in enumerate(episodes):
        T = len(ep.state)
        L = T if episode_length is None else int(episode_length)
        if L < T:
            ep.record["warnings"].append(f"cut from {T} to {L} frames (--episode-length)")
        qvel = (
            np.gradient(ep.state.astype(np.float64), ep.t, axis=0)
            if T > 1
            else np.zeros_like(ep.state, dtype=np.float64)
        )
        qvel = np.concatenate([qvel, np.zeros((max(L - T, 0), qvel.shape[1]))])[:L]
        t = np.arange(L, dtype=np.float64) / ds.fps if L != T else ep.t
        file = root / f"episode_{i}.hdf5"
        with h5py.File(file, "w") as f:
            f.attrs["sim"] = False
            f.attrs["compress"] = False
            f.attrs["fps"] = ds.fps
            f.attrs["demo_id"] = ep.demo_id
            f.attrs["rope_id"] = ep.rope_id
            f.attrs["split"] = ep.split
            f.attrs["true_length"] = min(T, L)  # frames before the held padding
            rev = ep.record.get("revision")
            f.attrs["revision"] = -1 if rev is None else int(rev)
            obs = f.create_group("observations")
            obs.create_dataset("qpos", data=hold_last(ep.state, L))
            obs.create_dataset("qvel", data=qvel.astype(np.float32))
            obs.create_dataset("particles", data=hold_last(ep.particles, L))
            images = obs.create_group("images")
            for cam, path in ep.wrist.items():
                frames = hold_last(read_mp4(path), L)
                images.create_dataset(
                    cam, data=frames, chunks=(1, *frames.shape[1:]), dtype=np.uint8
                )
            f.create_dataset("action", data=hold_last(ep.action, L))
            f.create_dataset("t", data=t)
        record = {**ep.record, "episode_index": i, "file": file.name}
        if L != T:
            record["true_length"] = min(T, L)
        records.append(record)
    return records
