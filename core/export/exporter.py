"""Dataset exports for training elsewhere: LeRobot v3.0, ACT-style HDF5 episodes, plain NPZ.

Each demo is exported with its latest revision: particles come from derived/playback.npz and
the manifest (ropetwin_manifest.json) records, per demo, which revision the export is based
on and which revision its playback was made from (stale or missing playback is recorded, not
hidden). The export is built in a hidden temp folder beside OUT and renamed into place at the
end, so an interrupted export never leaves a half one that looks valid; the next export to
the same OUT removes the temp folders of writers that died.
"""

from __future__ import annotations

import functools
import os
import shutil
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.data.atomic import atomic_write_json, replace_dir
from core.data.provenance import code_version
from core.data.store import Dataset
from core.export.act_hdf5 import write_act_hdf5
from core.export.episodes import EpisodeData, load_episode, select_demos
from core.export.lerobot import write_lerobot
from core.export.npz import write_npz
from core.export.swap import MANIFEST, recover_interrupted_export, temp_name

FORMATS = ("lerobot", "act-hdf5", "npz")
WRITERS = {"lerobot": write_lerobot, "act-hdf5": write_act_hdf5, "npz": write_npz}


class ExportError(RuntimeError):
    """The export could not be made (nothing usable to export, OUT exists, ...)."""


@dataclass
class ExportResult:
    """What export_dataset wrote."""

    path: Path
    format: str
    episodes: list[dict[str, Any]]  # manifest entries of exported demos
    skipped: list[dict[str, Any]]  # {"id", "reason"}
    seconds: float

    @property
    def n_episodes(self) -> int:
        return len(self.episodes)


def export_dataset(
    dataset: Dataset | str | os.PathLike[str],
    out: str | os.PathLike[str],
    format: str,
    splits: list[str] | None = None,
    reviewed_only: bool = False,
    progress: bool | Callable[[int, int], None] = True,
    overwrite: bool = False,
    missing_playback: str = "skip",
    episode_length: int | str | None = None,
) -> ExportResult:
    """Export `dataset` to `out` in `format` ("lerobot" | "act-hdf5" | "npz").

    progress: True for a tqdm bar, False for none, or a callback(done, total) (the app's bar).
    episode_length (act-hdf5 only): every episode padded (last frame held) or cut to this many
    frames, or "max" for the longest selected demo, so stock ACT can stack the episodes.
    """
    if format not in FORMATS:
        raise ValueError(f"unknown export format {format!r}; choose one of {FORMATS}")
    if episode_length is not None and format != "act-hdf5":
        raise ValueError("episode_length applies to the act-hdf5 format only")
    if episode_length is not None and episode_length != "max":
        if not str(episode_length).isdigit() or int(episode_length) < 1:
            raise ValueError(
                f"episode_length must be a positive integer or 'max', got {episode_length!r}"
            )
    if missing_playback not in ("skip", "static"):
        raise ValueError("missing_playback must be 'skip' or 'static'")
    start = time.perf_counter()
    ds = dataset if isinstance(dataset, Dataset) else Dataset.open(dataset)
    out = Path(out)
    ds_root, out_abs = Path(ds.path).resolve(), out.resolve()
    if out_abs == ds_root or out_abs in ds_root.parents or (out_abs / "dataset.json").exists():
        raise ExportError(f"{out}: refusing to export over a dataset (or a folder holding it)")
    restored = recover_interrupted_export(out)
    if out.exists() and not overwrite:
        again = " (restored the previous export an interrupted overwrite had set aside)"
        raise ExportError(
            f"{out}: already exists{again if restored else ''} (pass overwrite=True / --overwrite)"
        )
    demos, skipped = select_demos(ds, splits, reviewed_only)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / temp_name(out)
    tmp.mkdir()
    total = len(demos)
    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=total, desc=f"export {format}", unit="demo")

    def tick(done: int) -> None:
        if bar is not None:
            bar.update(1)
        elif callable(progress):
            progress(done, total)

    def episodes() -> Iterator[EpisodeData]:
        done = 0
        for demo in demos:
            ep = load_episode(demo, missing_playback)
            done += 1
            if isinstance(ep, str):
                skipped.append({"id": demo.id, "reason": ep})
                tick(done)
                continue
            yield ep
            tick(done)

    writer = WRITERS[format]
    if episode_length is not None:
        n = max((d.meta.n_frames for d in demos), default=1) if episode_length == "max" else 0
        writer = functools.partial(writer, episode_length=n or int(episode_length))
    try:
        records = writer(ds, tmp, episodes())
        if not records:
            raise ExportError(
                f"{ds.path}: nothing to export ({len(skipped)} demos skipped: "
                + "; ".join(f"{s['id']}: {s['reason']}" for s in skipped[:5])
                + ")"
            )
        manifest = {
            "format": format,
            "dataset": str(ds.path),
            "dataset_name": ds.name,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "code_version": code_version(),
            "fps": ds.fps,
            "splits": splits,
            "reviewed_only": reviewed_only,
            "missing_playback": missing_playback,
            "episode_length": getattr(writer, "keywords", {}).get("episode_length"),
            "episodes": records,
            "skipped": skipped,
        }
        atomic_write_json(tmp / MANIFEST, manifest)
        replace_dir(tmp, out)  # one atomic swap where it can: `out` is never missing
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    return ExportResult(out, format, records, skipped, time.perf_counter() - start)
