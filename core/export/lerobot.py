"""The LeRobot v3.0 export (LeRobot 0.4's layout: multi-episode parquet and mp4 files, meta/).

`observation.state` = poses[t], `action` = poses[t + 1] (last repeated), `observation.particles`
the playback rope, `observation.images.<cam>` the wrist videos.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from core.data.atomic import atomic_write_json
from core.data.store import Dataset
from core.export.episodes import EpisodeData

ARM_NAMES = [
    f"{arm}_{f}"
    for arm in ("left", "right")
    for f in ("x", "y", "z", "qx", "qy", "qz", "qw", "open")
]
TASK = "untangle the rope"

# LeRobot v3.0 constants (as in lerobot/datasets/utils.py)
LEROBOT_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
VIDEO_FILE_MB = 500
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"


class _Stats:
    """Running min/max/mean/std/count over the first axis."""

    def __init__(self) -> None:
        self.n = 0
        self.s = self.ss = self.lo = self.hi = None

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64)
        s, ss, lo, hi = x.sum(0), (x * x).sum(0), x.min(0), x.max(0)
        if self.n == 0:
            self.s, self.ss, self.lo, self.hi = s, ss, lo, hi
        else:
            self.s, self.ss = self.s + s, self.ss + ss
            self.lo, self.hi = np.minimum(self.lo, lo), np.maximum(self.hi, hi)
        self.n += len(x)

    def to_dict(self) -> dict[str, Any]:
        mean = self.s / self.n
        std = np.sqrt(np.maximum(self.ss / self.n - mean * mean, 0.0))
        return {
            "min": self.lo.tolist(),
            "max": self.hi.tolist(),
            "mean": mean.tolist(),
            "std": std.tolist(),
            "count": [int(self.n)],
        }


class _RotatingFile:
    """chunk/file indices of LeRobot's multi-episode files: a new file once one is full."""

    def __init__(self, limit_bytes: float) -> None:
        self.limit = limit_bytes
        self.chunk = 0
        self.file = 0
        self.bytes = 0.0
        self.started = False

    def place(self, nbytes: float) -> tuple[int, int, bool]:
        """(chunk, file, new_file) for an episode of `nbytes`."""
        new = not self.started
        if self.started and self.bytes + nbytes > self.limit:
            self.file += 1
            if self.file >= CHUNKS_SIZE:
                self.chunk, self.file = self.chunk + 1, 0
            self.bytes = 0.0
            new = True
        self.started = True
        self.bytes += nbytes
        return self.chunk, self.file, new


def _vec_type(pa, n: int):
    return pa.list_(pa.float32(), n)


def _fixed_lists(pa, arr: np.ndarray):
    """(T, n) float32 -> fixed_size_list<float32>[n] without going through Python lists."""
    arr = np.ascontiguousarray(arr, dtype=np.float32)
    return pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), arr.shape[1])


def _nested_lists(pa, arr: np.ndarray):
    """(T, N, 3) float32 -> list<list<float32>> (the storage of HF datasets' Array2D)."""
    arr = np.ascontiguousarray(arr, dtype=np.float32)
    T, N, C = arr.shape
    inner = pa.ListArray.from_arrays(
        pa.array(np.arange(0, T * N * C + 1, C, dtype=np.int32)), pa.array(arr.reshape(-1))
    )
    return pa.ListArray.from_arrays(pa.array(np.arange(0, T * N + 1, N, dtype=np.int32)), inner)


def write_lerobot(ds: Dataset, root: Path, episodes: Iterator[EpisodeData]) -> list[dict[str, Any]]:
    """A LeRobot v3.0 dataset in `root`: data/, videos/, meta/ (episodes, tasks, info, stats)."""
    out = LeRobotWriter(root, ds.fps)
    try:
        for ep in episodes:
            out.add(ep)
    finally:
        out.close()
    if out.records:
        out.finish()
    return out.records


class LeRobotWriter:
    """Episodes into LeRobot's multi-episode files (parquet rows, one mp4 per camera and file),
    with per-episode rows and running stats; `finish` writes meta/. The first episode fixes
    the particle count and cameras: later ones that differ are skipped with a warning."""

    def __init__(self, root: Path, fps: int) -> None:
        self.root, self.fps = root, fps
        self.records: list[dict[str, Any]] = []
        self.ep_rows: list[dict[str, Any]] = []
        keys = ("observation.state", "action", "observation.particles", "timestamp")
        keys += ("frame_index", "episode_index", "index", "task_index")
        self.stats = {k: _Stats() for k in keys}
        self.image_stats: dict[str, _Stats] = {}
        self.data_rot = _RotatingFile(DATA_FILE_MB * 1024**2)
        self.video_rot: dict[str, _RotatingFile] = {}
        self.data_writer: Any = None  # pyarrow.parquet.ParquetWriter of the current data file
        self.video_writers: dict[str, Any] = {}
        self.video_frames: dict[str, int] = {}  # frames already in each key's current file
        self.cams: list[str] | None = None
        self.cam_shape: dict[str, tuple[int, int]] = {}
        self.n_particles: int | None = None
        self.schema: Any = None
        self.global_index = 0
        self.split_ranges: dict[str, list[int]] = {}

    def add(self, ep: EpisodeData) -> None:
        """Write one episode (or record in its manifest entry why it was skipped)."""
        if self.n_particles is None:
            self._start(ep)
        skip = self._mismatch(ep)
        if skip:
            ep.record["warnings"].append(skip)
            return
        T = len(ep.state)
        ep_index = len(self.records)
        self.split_ranges.setdefault(ep.split, [ep_index, ep_index])[1] = ep_index + 1
        frame_index = np.arange(T, dtype=np.int64)
        index = self.global_index + frame_index
        ts = (frame_index / self.fps).astype(np.float32)
        chunk, file = self._write_rows(ep, ep_index, frame_index, index, ts)
        row: dict[str, Any] = {
            "episode_index": ep_index,
            "tasks": [TASK],
            "length": T,
            "data/chunk_index": chunk,
            "data/file_index": file,
            "dataset_from_index": int(self.global_index),
            "dataset_to_index": int(self.global_index + T),
        }
        for cam in self.cams or []:
            row.update(self._write_video(ep, cam))
        row["meta/episodes/chunk_index"] = 0
        row["meta/episodes/file_index"] = 0
        for key, arr in (
            ("observation.state", ep.state),
            ("action", ep.action),
            ("observation.particles", ep.particles),
            ("timestamp", ts[:, None]),
            ("frame_index", frame_index[:, None]),
            ("episode_index", np.full((T, 1), ep_index)),
            ("index", index[:, None]),
            ("task_index", np.zeros((T, 1))),
        ):
            self.stats[key].add(arr)
            ep_stats = _Stats()
            ep_stats.add(arr)
            for k, v in ep_stats.to_dict().items():
                row[f"stats/{key}/{k}"] = v
        self.ep_rows.append(row)
        self.global_index += T
        self.records.append({**ep.record, "episode_index": ep_index})

    def _start(self, ep: EpisodeData) -> None:
        import pyarrow as pa

        from core.data.video import video_info

        self.n_particles = ep.particles.shape[1]
        self.cams = sorted(ep.wrist)
        for cam in self.cams:
            _, h, w, _ = video_info(ep.wrist[cam])
            self.cam_shape[cam] = (h, w)
            self.video_rot[cam] = _RotatingFile(VIDEO_FILE_MB * 1024**2)
            self.image_stats[cam] = _Stats()
        self.schema = pa.schema(
            [
                ("observation.state", _vec_type(pa, 16)),
                ("action", _vec_type(pa, 16)),
                ("observation.particles", pa.list_(pa.list_(pa.float32()))),
                ("timestamp", pa.float32()),
                ("frame_index", pa.int64()),
                ("episode_index", pa.int64()),
                ("index", pa.int64()),
                ("task_index", pa.int64()),
            ]
        )

    def _mismatch(self, ep: EpisodeData) -> str | None:
        from core.data.video import video_info

        if ep.particles.shape[1] != self.n_particles:
            return "skipped: particle count differs from the first episode"
        if sorted(ep.wrist) != self.cams or any(
            video_info(ep.wrist[c])[1:3] != self.cam_shape[c] for c in self.cams
        ):
            return "skipped: wrist cameras differ from the first episode"
        return None

    def _write_rows(
        self,
        ep: EpisodeData,
        ep_index: int,
        frame_index: np.ndarray,
        index: np.ndarray,
        ts: np.ndarray,
    ) -> tuple[int, int]:
        """The episode's frames into the current data parquet file: (chunk, file) it went to."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        T = len(frame_index)
        table = pa.table(
            {
                "observation.state": _fixed_lists(pa, ep.state),
                "action": _fixed_lists(pa, ep.action),
                "observation.particles": _nested_lists(pa, ep.particles),
                "timestamp": pa.array(ts, type=pa.float32()),
                "frame_index": pa.array(frame_index),
                "episode_index": pa.array(np.full(T, ep_index, dtype=np.int64)),
                "index": pa.array(index),
                "task_index": pa.array(np.zeros(T, dtype=np.int64)),
            },
            schema=self.schema,
        )
        chunk, file, new = self.data_rot.place(T * (4 * (32 + 3 * self.n_particles) + 36))
        if new:
            if self.data_writer is not None:
                self.data_writer.close()
            path = self.root / DATA_PATH.format(chunk_index=chunk, file_index=file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.data_writer = pq.ParquetWriter(path, self.schema)
        self.data_writer.write_table(table)
        return chunk, file

    def _write_video(self, ep: EpisodeData, cam: str) -> dict[str, Any]:
        """The episode's frames of `cam` into its current mp4; the episode row's video keys."""
        import cv2

        from core.data.video import FOURCC, read_mp4

        T, fps = len(ep.state), self.fps
        key = f"observation.images.{cam}"
        frames = read_mp4(ep.wrist[cam])
        if len(frames) != T:
            frames = (
                frames[:T]
                if len(frames) > T
                else np.concatenate([frames, np.repeat(frames[-1:], T - len(frames), axis=0)])
            )
            ep.record["warnings"].append(f"wrist {cam}: frame count fixed to {T}")
        vchunk, vfile, vnew = self.video_rot[cam].place(frames.nbytes / 20.0)
        if vnew:
            if cam in self.video_writers:
                self.video_writers[cam].release()
            vpath = self.root / VIDEO_PATH.format(
                video_key=key, chunk_index=vchunk, file_index=vfile
            )
            vpath.parent.mkdir(parents=True, exist_ok=True)
            h, w = self.cam_shape[cam]
            self.video_writers[cam] = cv2.VideoWriter(
                str(vpath), cv2.VideoWriter_fourcc(*FOURCC), float(fps), (w, h)
            )
            self.video_frames[cam] = 0
        for frame in frames:
            self.video_writers[cam].write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        from_ts = self.video_frames[cam] / fps
        self.video_frames[cam] += T
        row: dict[str, Any] = {
            f"videos/{key}/chunk_index": vchunk,
            f"videos/{key}/file_index": vfile,
            f"videos/{key}/from_timestamp": float(from_ts),
            f"videos/{key}/to_timestamp": float(from_ts + T / fps),
        }
        # image stats on a subsample (every ~10th frame, every 4th pixel), as LeRobot does
        sub = frames[:: max(1, T // 10), ::4, ::4].reshape(-1, 3).astype(np.float64) / 255
        self.image_stats[cam].add(sub)
        ep_stats = _Stats()
        ep_stats.add(sub)
        for k, v in ep_stats.to_dict().items():
            row[f"stats/{key}/{k}"] = _image_stat(k, v)
        return row

    def close(self) -> None:
        """Close the open data and video files (also after a failure)."""
        if self.data_writer is not None:
            self.data_writer.close()
        for w in self.video_writers.values():
            w.release()

    def finish(self) -> None:
        """meta/: the episodes parquet, tasks, info.json (features) and stats.json."""
        import pandas as pd
        import pyarrow as pa
        import pyarrow.parquet as pq

        meta = self.root / "meta"
        episodes_file = self.root / EPISODES_PATH.format(chunk_index=0, file_index=0)
        episodes_file.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(self.ep_rows), episodes_file)
        tasks = pd.DataFrame({"task_index": [0]}, index=pd.Index([TASK], name="task"))
        tasks.to_parquet(meta / "tasks.parquet")
        info = {
            "codebase_version": LEROBOT_VERSION,
            "robot_type": "bimanual_ee_pose",
            "total_episodes": len(self.records),
            "total_frames": int(self.global_index),
            "total_tasks": 1,
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILE_MB,
            "video_files_size_in_mb": VIDEO_FILE_MB,
            "fps": self.fps,
            "splits": {k: f"{a}:{b}" for k, (a, b) in self.split_ranges.items()},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if self.cams else None,
            "features": self._features(),
        }
        atomic_write_json(meta / "info.json", info)
        all_stats = {k: s.to_dict() for k, s in self.stats.items()}
        for cam, s in self.image_stats.items():
            all_stats[f"observation.images.{cam}"] = {
                k: _image_stat(k, v) for k, v in s.to_dict().items()
            }
        atomic_write_json(meta / "stats.json", all_stats)

    def _features(self) -> dict[str, Any]:
        features: dict[str, Any] = {
            "observation.state": {"dtype": "float32", "shape": [16], "names": ARM_NAMES},
            "action": {"dtype": "float32", "shape": [16], "names": ARM_NAMES},
            "observation.particles": {
                "dtype": "float32",
                "shape": [self.n_particles, 3],
                "names": ["particle", "xyz"],
            },
        }
        for cam in self.cams or []:
            h, w = self.cam_shape[cam]
            features[f"observation.images.{cam}"] = {
                "dtype": "video",
                "shape": [h, w, 3],
                "names": ["height", "width", "channels"],
                "info": {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": "mpeg4",
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": False,
                    "video.fps": self.fps,
                    "video.channels": 3,
                    "has_audio": False,
                },
            }
        scalar = {"shape": [1], "names": None}
        features.update(
            {
                "timestamp": {"dtype": "float32", **scalar},
                "frame_index": {"dtype": "int64", **scalar},
                "episode_index": {"dtype": "int64", **scalar},
                "index": {"dtype": "int64", **scalar},
                "task_index": {"dtype": "int64", **scalar},
            }
        )
        return features


def _image_stat(name: str, value: list) -> list:
    """LeRobot keeps per-channel image stats with shape (3, 1, 1); count stays (1,)."""
    if name == "count":
        return value
    return [[[float(v)]] for v in value]
