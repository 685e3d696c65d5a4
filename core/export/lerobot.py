"""The LeRobot v3.0 export (LeRobot 0.4's layout: multi-episode parquet and mp4 files, meta/).

`observation.state` = poses[t], `action` = poses[t + 1] (last repeated), `observation.particles`
the playback rope (N, 3) and the same flattened as `observation.environment_state` (3N,), the
key LeRobot's policies read; `observation.images.<cam>` the wrist videos (H.264).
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


QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # LeRobot 0.4's DEFAULT_QUANTILES: q01 .. q99


def _quantile_key(q: float) -> str:
    return f"q{round(q * 100):02d}"


def feature_stats(x: np.ndarray) -> dict[str, np.ndarray]:
    """One episode's stats over the first axis (frames), as LeRobot 0.4 keeps them: min, max,
    mean, std, count and the q01..q99 quantiles."""
    x = np.asarray(x, dtype=np.float64)
    stats = {
        "min": x.min(0),
        "max": x.max(0),
        "mean": x.mean(0),
        "std": x.std(0),
        "count": np.array([len(x)]),
    }
    for q, value in zip(QUANTILES, np.quantile(x, QUANTILES, axis=0), strict=True):
        stats[_quantile_key(q)] = value
    return stats


def _channel_histograms(frames: np.ndarray, block: int = 64) -> np.ndarray:
    """(3, 256) int64 pixel counts per channel (OpenCV's calcHist, ~10x numpy's bincount; its
    float32 counts are exact below 2^24, so frames are counted `block` at a time)."""
    import cv2

    hist = np.zeros((3, 256), dtype=np.int64)
    for i in range(0, len(frames), block):
        img = np.ascontiguousarray(frames[i : i + block]).reshape(-1, frames.shape[2], 3)
        for c in range(3):
            hist[c] += cv2.calcHist([img], [c], None, [256], [0, 256]).ravel().astype(np.int64)
    return hist


def image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """`feature_stats` of uint8 RGB frames (n, h, w, 3) as per-channel values in [0, 1], exact
    (numpy's linear quantiles) from each channel's 256-bin histogram; count = n frames."""
    n_px = int(np.prod(frames.shape[:3]))
    hist = _channel_histograms(frames)
    v = np.arange(256) / 255.0
    mean = hist @ v / n_px
    var = (hist * (v[None, :] - mean[:, None]) ** 2).sum(1) / n_px
    cum = np.cumsum(hist, axis=1)
    nz = hist > 0
    stats = {
        "min": v[nz.argmax(1)],
        "max": v[255 - nz[:, ::-1].argmax(1)],
        "mean": mean,
        "std": np.sqrt(var),
        "count": np.array([len(frames)]),
    }

    def order_stat(k: int) -> np.ndarray:  # the k-th smallest value of each channel
        return v[[np.searchsorted(cum[c], k, side="right") for c in range(3)]]

    for q in QUANTILES:
        h = (n_px - 1) * q
        lo = int(np.floor(h))
        x_lo = order_stat(lo)
        x_hi = order_stat(min(lo + 1, n_px - 1))
        stats[_quantile_key(q)] = x_lo + (h - lo) * (x_hi - x_lo)
    return stats


def aggregate_stats(episodes: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Dataset stats from per-episode ones, as LeRobot 0.4.4's `aggregate_feature_stats`:
    exact min/max/mean/std (count-weighted, parallel variance), quantiles count-weighted means
    of the episodes' quantiles."""
    counts = np.stack([e["count"] for e in episodes]).astype(np.float64)
    total = counts.sum(0)
    means = np.stack([e["mean"] for e in episodes])
    w = counts.reshape(-1, *([1] * (means.ndim - 1)))
    mean = (means * w).sum(0) / total
    var = ((np.stack([e["std"] for e in episodes]) ** 2 + (means - mean) ** 2) * w).sum(0) / total
    out = {
        "min": np.min([e["min"] for e in episodes], axis=0),
        "max": np.max([e["max"] for e in episodes], axis=0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": total.astype(np.int64),
    }
    for q in map(_quantile_key, QUANTILES):
        out[q] = (np.stack([e[q] for e in episodes]) * w).sum(0) / total
    return out


def _stats_json(stats: dict[str, np.ndarray], image: bool = False) -> dict[str, list]:
    """JSON lists; image stats per channel with shape (3, 1, 1), count stays (1,)."""
    return {
        k: (v.reshape(-1, 1, 1) if image and k != "count" else v).tolist() for k, v in stats.items()
    }


class _RotatingFile:
    """chunk/file indices of LeRobot's multi-episode files: a new file once one is full."""

    def __init__(self, limit_bytes: float) -> None:
        self.limit = limit_bytes
        self.chunk = 0
        self.file = 0
        self.bytes = 0.0
        self.started = False

    def place(self, nbytes: float, new: bool = False) -> tuple[int, int, bool]:
        """(chunk, file, new_file) for an episode of `nbytes`; `new` forces a new file."""
        if self.started and (new or self.bytes + nbytes > self.limit):
            self.file += 1
            if self.file >= CHUNKS_SIZE:
                self.chunk, self.file = self.chunk + 1, 0
            self.bytes = 0.0
            new = True
        new = new or not self.started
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


def sample_indices(T: int) -> np.ndarray:
    """The frames LeRobot 0.4 computes an episode's image stats on: all of them below 100,
    else ~T^0.75 (100 to 10,000) evenly spaced."""
    n = T if T < 100 else max(100, min(int(T**0.75), 10_000))
    return np.unique(np.round(np.linspace(0, T - 1, n)).astype(int))


def downsample(frames: np.ndarray) -> np.ndarray:
    """Every k-th pixel of views of 300 px or more (to ~150 px), as LeRobot's stats do."""
    h, w = frames.shape[1:3]
    if max(h, w) < 300:
        return frames
    k = int(max(h, w) / 150)
    return frames[:, ::k, ::k]


def sample_frames(frames: np.ndarray) -> np.ndarray:
    """`frames` (T, H, W, 3) as LeRobot samples them for image stats."""
    return downsample(frames[sample_indices(len(frames))])


class LeRobotWriter:
    """Episodes into LeRobot's multi-episode files (parquet rows, one mp4 per camera and file),
    with per-episode rows and stats; `finish` writes meta/. The wrist streams are copied in as
    they are stored (H.264, no re-encode). The first episode fixes the particle count and
    cameras: later ones that differ are skipped with a warning."""

    def __init__(self, root: Path, fps: int) -> None:
        self.root, self.fps = root, fps
        self.records: list[dict[str, Any]] = []
        self.ep_rows: list[dict[str, Any]] = []
        self.ep_stats: dict[str, list[dict[str, np.ndarray]]] = {}
        self.data_rot = _RotatingFile(DATA_FILE_MB * 1024**2)
        self.video_rot: dict[str, _RotatingFile] = {}
        self.data_writer: Any = None  # pyarrow.parquet.ParquetWriter of the current data file
        self.videos: dict[str, Any] = {}  # camera -> core.data.video.Mp4Concat of its file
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
            ("observation.environment_state", ep.particles.reshape(T, -1)),
            ("timestamp", ts),
            ("frame_index", frame_index),
            ("episode_index", np.full(T, ep_index)),
            ("index", index),
            ("task_index", np.zeros(T)),
        ):
            stats = feature_stats(arr.reshape(T, -1) if arr.ndim == 1 else arr)
            self.ep_stats.setdefault(key, []).append(stats)
            for k, v in _stats_json(stats).items():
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
            info = video_info(ep.wrist[cam])
            self.cam_shape[cam] = (info.height, info.width)
            self.video_rot[cam] = _RotatingFile(VIDEO_FILE_MB * 1024**2)
        self.schema = pa.schema(
            [
                ("observation.state", _vec_type(pa, 16)),
                ("action", _vec_type(pa, 16)),
                ("observation.particles", pa.list_(pa.list_(pa.float32()))),
                ("observation.environment_state", _vec_type(pa, 3 * self.n_particles)),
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
                "observation.environment_state": _fixed_lists(pa, ep.particles.reshape(T, -1)),
                "timestamp": pa.array(ts, type=pa.float32()),
                "frame_index": pa.array(frame_index),
                "episode_index": pa.array(np.full(T, ep_index, dtype=np.int64)),
                "index": pa.array(index),
                "task_index": pa.array(np.zeros(T, dtype=np.int64)),
            },
            schema=self.schema,
        )
        chunk, file, new = self.data_rot.place(T * (4 * (32 + 6 * self.n_particles) + 36))
        if new:
            if self.data_writer is not None:
                self.data_writer.close()
            path = self.root / DATA_PATH.format(chunk_index=chunk, file_index=file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.data_writer = pq.ParquetWriter(path, self.schema)
        self.data_writer.write_table(table)
        return chunk, file

    def _episode_video(self, ep: EpisodeData, cam: str) -> tuple[bytes, np.ndarray]:
        """The episode's H.264 stream of `cam` (as stored; an older stream, or one whose length
        is not the episode's, is encoded once here) and the frames its image stats are on."""
        from core.data.video import encode_mp4, h264_mp4, read_mp4, video_info

        T = len(ep.state)
        data = h264_mp4(ep.wrist[cam], self.fps)
        if video_info(data).n_frames == T:
            return data, downsample(read_mp4(data, indices=sample_indices(T)))
        frames = read_mp4(data)
        frames = (
            frames[:T]
            if len(frames) > T
            else np.concatenate([frames, np.repeat(frames[-1:], T - len(frames), axis=0)])
        )
        ep.record["warnings"].append(f"wrist {cam}: frame count fixed to {T}")
        return encode_mp4(frames, self.fps, what=ep.wrist[cam]), sample_frames(frames)

    def _write_video(self, ep: EpisodeData, cam: str) -> dict[str, Any]:
        """The episode's stream of `cam` appended to its current mp4; the row's video keys."""
        from core.data.video import Mp4Concat

        T, key = len(ep.state), f"observation.images.{cam}"
        data, sampled = self._episode_video(ep, cam)
        current = self.videos.get(cam)
        vchunk, vfile, vnew = self.video_rot[cam].place(
            len(data), new=current is not None and not current.accepts(data)
        )
        if vnew:
            if current is not None:
                current.close()
            vpath = self.root / VIDEO_PATH.format(
                video_key=key, chunk_index=vchunk, file_index=vfile
            )
            self.videos[cam] = Mp4Concat(vpath, self.fps)
        from_ts, _ = self.videos[cam].add(data)
        row: dict[str, Any] = {
            f"videos/{key}/chunk_index": vchunk,
            f"videos/{key}/file_index": vfile,
            f"videos/{key}/from_timestamp": float(from_ts),
            f"videos/{key}/to_timestamp": float(from_ts + T / self.fps),
        }
        stats = image_stats(sampled)
        self.ep_stats.setdefault(key, []).append(stats)
        for k, v in _stats_json(stats, image=True).items():
            row[f"stats/{key}/{k}"] = v
        return row

    def close(self) -> None:
        """Close the open data and video files (also after a failure)."""
        if self.data_writer is not None:
            self.data_writer.close()
        for v in self.videos.values():
            v.close()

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
        all_stats = {
            key: _stats_json(aggregate_stats(eps), image=key.startswith("observation.images."))
            for key, eps in self.ep_stats.items()
        }
        atomic_write_json(meta / "stats.json", all_stats)

    def _features(self) -> dict[str, Any]:
        from core.data.video import CODEC, PIX_FMT

        n = self.n_particles
        features: dict[str, Any] = {
            "observation.state": {"dtype": "float32", "shape": [16], "names": ARM_NAMES},
            "action": {"dtype": "float32", "shape": [16], "names": ARM_NAMES},
            "observation.particles": {
                "dtype": "float32",
                "shape": [n, 3],
                "names": ["particle", "xyz"],
            },
            "observation.environment_state": {
                "dtype": "float32",
                "shape": [3 * n],
                "names": [f"p{i:03d}_{c}" for i in range(n) for c in "xyz"],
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
                    "video.codec": CODEC,
                    "video.pix_fmt": PIX_FMT,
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
