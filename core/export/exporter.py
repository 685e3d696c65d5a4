"""Dataset exports for training elsewhere: LeRobot v3.0, ACT-style HDF5 episodes, plain NPZ.

Each demo is exported with its latest revision: particles come from derived/playback.npz and
the manifest (ropetwin_manifest.json) records, per demo, which revision the export is based
on and which revision its playback was made from (stale or missing playback is recorded, not
hidden). The export is built in a hidden temp folder beside OUT and renamed into place at the
end, so an interrupted export never leaves a half one that looks valid; the next export to
the same OUT removes the temp folders of writers that died.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import socket
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.data.atomic import atomic_write_json, exchange_paths
from core.data.conventions import actions_from_poses
from core.data.provenance import code_version
from core.data.store import Dataset, Demo
from core.perception.derived import initial_particles
from core.sim.derived import read_playback_particles

FORMATS = ("lerobot", "act-hdf5", "npz")
MANIFEST = "ropetwin_manifest.json"
SPLIT_ORDER = ("train", "val", "test")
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


class ExportError(RuntimeError):
    """The export could not be made (nothing usable to export, OUT exists, ...)."""


@dataclass
class EpisodeData:
    """Everything one exported episode holds, at the dataset fps."""

    demo_id: str
    rope_id: str
    split: str
    t: np.ndarray  # (T,) float64 seconds from the start
    state: np.ndarray  # (T, 16) float32: poses[t]
    action: np.ndarray  # (T, 16) float32: poses[t+1], last repeated
    particles: np.ndarray  # (T, N, 3) float32
    wrist: dict[str, Path]  # camera -> mp4 path (decoded only when needed)
    record: dict[str, Any] = field(default_factory=dict)  # manifest entry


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


def _split_rank(split: str) -> tuple[int, str]:
    return (SPLIT_ORDER.index(split), "") if split in SPLIT_ORDER else (len(SPLIT_ORDER), split)


def load_episode(demo: Demo, missing_playback: str = "skip") -> EpisodeData | str:
    """Gather one demo's export data; returns the reason (str) when it cannot be exported.

    missing_playback: "skip" the demo, or "static" = repeat the current initial particles
    (latest revision, else perception) over every frame; either way the manifest says so.
    """
    meta = demo.meta
    try:
        t = demo.times()
        poses = demo.poses()
    except Exception as exc:
        return f"no teleop trajectory ({exc})"
    store = demo.revisions()
    latest = store.latest_number()
    prov = demo.provenance().get("playback", {})
    pb_rev = prov.get("revision") if isinstance(prov, dict) else None
    record: dict[str, Any] = {
        "id": meta.id,
        "rope_id": meta.rope_id,
        "split": meta.split,
        "n_frames": int(len(poses)),
        "revision": latest,
        "review": demo.review().get("state", "unreviewed"),
        "warnings": [],
    }
    particles = read_playback_particles(demo)
    if particles is not None:
        record["particles_source"] = "playback"
        record["playback_revision"] = pb_rev
        if pb_rev != latest:
            record["warnings"].append(
                f"playback was made from revision {pb_rev}, the latest is {latest}: "
                "particles do not reflect the latest correction"
            )
        if len(particles) != len(poses):
            return f"playback has {len(particles)} frames, teleop has {len(poses)}"
    else:
        if missing_playback != "static":
            return "no derived/playback.npz (run `ropetwin process` first)"
        try:
            p0 = initial_particles(demo)
        except Exception as exc:
            return f"no playback and no initial particles ({exc})"
        particles = np.repeat(p0[None], len(poses), axis=0)
        record["particles_source"] = "static-initial-state"
        record["playback_revision"] = None
        record["warnings"].append("no playback: particles are the initial state repeated")
    actions = actions_from_poses(poses)
    wrist = {cam: demo.wrist_path(cam) for cam in demo.wrist_cameras()}
    return EpisodeData(
        demo_id=meta.id,
        rope_id=meta.rope_id,
        split=meta.split,
        t=np.asarray(t, dtype=np.float64) - float(t[0]),
        state=poses.astype(np.float32),
        action=actions.astype(np.float32),
        particles=np.asarray(particles, dtype=np.float32),
        wrist=wrist,
        record=record,
    )


def select_demos(
    dataset: Dataset, splits: list[str] | None = None, reviewed_only: bool = False
) -> tuple[list[Demo], list[dict[str, Any]]]:
    """The demos to export, ordered by split (train, val, test, others) then id."""
    chosen, skipped = [], []
    infos = sorted(dataset.list_demos(), key=lambda i: (_split_rank(i.split), i.id))
    for info in infos:
        if splits and info.split not in splits:
            continue
        demo = dataset.demo(info.id)
        if reviewed_only and demo.review().get("state") != "reviewed":
            skipped.append({"id": info.id, "reason": "not reviewed"})
            continue
        chosen.append(demo)
    return chosen, skipped


HOST_TAG = hashlib.sha1(socket.gethostname().encode()).hexdigest()[:8]
TEMP_RE = re.compile(r"^\..+\.tmp-(?P<host>[0-9a-f]{8})-(?P<pid>\d+)-[0-9a-f]{8}$")
ORPHAN_AGE_S = 24 * 3600  # an unstamped temp folder (older versions) is dropped after this


def temp_name(out: Path) -> str:
    """`.OUT.tmp-<host>-<pid>-<random>`: the writer is in the name, made with the folder."""
    return f".{out.name}.tmp-{HOST_TAG}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _writer_gone(tmp: Path) -> bool:
    """Whether the process that made temp folder `tmp` is no longer running on this host."""
    m = TEMP_RE.match(tmp.name)
    if m is None:
        try:
            return time.time() - tmp.stat().st_mtime > ORPHAN_AGE_S
        except OSError:
            return False
    pid = int(m["pid"])
    if m["host"] != HOST_TAG or pid == os.getpid():
        return False  # another machine's export (shared disk), or this process's own
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OSError:
        return False  # alive, another user's
    return False


def recover_interrupted_export(out: str | os.PathLike[str]) -> bool:
    """Undo what a killed export can leave: the previous export set aside as `.OUT.old-*`
    with OUT missing (where the atomic swap is not available) is renamed back; set-aside
    copies next to a present OUT are removed, as are the temp folders of exports beside OUT
    whose writer process has died. Returns whether a previous export was restored."""
    out = Path(out)
    if not out.parent.is_dir():
        return False
    for tmp in out.parent.glob(".*.tmp-*"):  # stamped ones of any export here, OUT's unstamped
        ours = TEMP_RE.match(tmp.name) or tmp.name.startswith(f".{out.name}.tmp-")
        if ours and tmp.is_dir() and _writer_gone(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
    olds = sorted(out.parent.glob(f".{out.name}.old-*"), key=lambda p: p.stat().st_mtime)
    restored = False
    if olds and not out.exists() and (olds[-1] / MANIFEST).exists():
        os.rename(olds.pop(), out)
        restored = True
    for p in olds:
        shutil.rmtree(p, ignore_errors=True)
    return restored


def export_dataset(
    dataset: Dataset | str | os.PathLike[str],
    out: str | os.PathLike[str],
    format: str,
    splits: list[str] | None = None,
    reviewed_only: bool = False,
    progress: bool | Callable[[int, int], None] = True,
    overwrite: bool = False,
    missing_playback: str = "skip",
) -> ExportResult:
    """Export `dataset` to `out` in `format` ("lerobot" | "act-hdf5" | "npz").

    progress: True for a tqdm bar, False for none, or a callback(done, total) (the app's bar).
    """
    if format not in FORMATS:
        raise ValueError(f"unknown export format {format!r}; choose one of {FORMATS}")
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

    try:
        writer = {"lerobot": _write_lerobot, "act-hdf5": _write_act_hdf5, "npz": _write_npz}[format]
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
            "episodes": records,
            "skipped": skipped,
        }
        atomic_write_json(tmp / MANIFEST, manifest)
        if out.exists():
            if exchange_paths(tmp, out):  # one atomic swap: `out` is never missing
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                trash = out.parent / f".{out.name}.old-{uuid.uuid4().hex[:8]}"
                os.rename(out, trash)
                os.rename(tmp, out)
                shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    return ExportResult(out, format, records, skipped, time.perf_counter() - start)


# -- npz -----------------------------------------------------------------------------------
def _write_npz(ds: Dataset, root: Path, episodes: Iterator[EpisodeData]) -> list[dict[str, Any]]:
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


# -- ACT HDF5 ------------------------------------------------------------------------------
def _write_act_hdf5(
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


# -- LeRobot v3.0 --------------------------------------------------------------------------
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


def _write_lerobot(
    ds: Dataset, root: Path, episodes: Iterator[EpisodeData]
) -> list[dict[str, Any]]:
    import cv2
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    from core.data.video import FOURCC, read_mp4, video_info

    fps = ds.fps
    records: list[dict[str, Any]] = []
    ep_rows: list[dict[str, Any]] = []
    stats = {k: _Stats() for k in ("observation.state", "action", "observation.particles")}
    stats.update({k: _Stats() for k in ("timestamp", "frame_index", "episode_index", "index")})
    stats["task_index"] = _Stats()
    image_stats: dict[str, _Stats] = {}
    data_rot = _RotatingFile(DATA_FILE_MB * 1024**2)
    video_rot: dict[str, _RotatingFile] = {}
    data_writer: pq.ParquetWriter | None = None
    video_writers: dict[str, Any] = {}
    video_frames: dict[str, int] = {}  # frames already in the current file of each video key
    cams: list[str] | None = None
    cam_shape: dict[str, tuple[int, int]] = {}
    n_particles: int | None = None
    schema = None
    global_index = 0
    split_ranges: dict[str, list[int]] = {}

    try:
        for ep in episodes:
            T = len(ep.state)
            if n_particles is None:
                n_particles = ep.particles.shape[1]
                cams = sorted(ep.wrist)
                for cam in cams:
                    _, h, w, _ = video_info(ep.wrist[cam])
                    cam_shape[cam] = (h, w)
                    video_rot[cam] = _RotatingFile(VIDEO_FILE_MB * 1024**2)
                    image_stats[cam] = _Stats()
                schema = pa.schema(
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
            if ep.particles.shape[1] != n_particles:
                ep.record["warnings"].append(
                    "skipped: particle count differs from the first episode"
                )
                continue
            if sorted(ep.wrist) != cams or any(
                video_info(ep.wrist[c])[1:3] != cam_shape[c] for c in cams
            ):
                ep.record["warnings"].append("skipped: wrist cameras differ from the first episode")
                continue
            ep_index = len(records)
            split_ranges.setdefault(ep.split, [ep_index, ep_index])[1] = ep_index + 1
            frame_index = np.arange(T, dtype=np.int64)
            index = global_index + frame_index
            ts = (frame_index / fps).astype(np.float32)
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
                schema=schema,
            )
            chunk, file, new = data_rot.place(T * (4 * (32 + 3 * n_particles) + 36))
            if new:
                if data_writer is not None:
                    data_writer.close()
                path = root / DATA_PATH.format(chunk_index=chunk, file_index=file)
                path.parent.mkdir(parents=True, exist_ok=True)
                data_writer = pq.ParquetWriter(path, schema)
            data_writer.write_table(table)

            row: dict[str, Any] = {
                "episode_index": ep_index,
                "tasks": [TASK],
                "length": T,
                "data/chunk_index": chunk,
                "data/file_index": file,
                "dataset_from_index": int(global_index),
                "dataset_to_index": int(global_index + T),
            }
            for cam in cams:
                key = f"observation.images.{cam}"
                frames = read_mp4(ep.wrist[cam])
                if len(frames) != T:
                    frames = (
                        frames[:T]
                        if len(frames) > T
                        else np.concatenate(
                            [frames, np.repeat(frames[-1:], T - len(frames), axis=0)]
                        )
                    )
                    ep.record["warnings"].append(f"wrist {cam}: frame count fixed to {T}")
                vchunk, vfile, vnew = video_rot[cam].place(frames.nbytes / 20.0)
                if vnew:
                    if cam in video_writers:
                        video_writers[cam].release()
                    vpath = root / VIDEO_PATH.format(
                        video_key=key, chunk_index=vchunk, file_index=vfile
                    )
                    vpath.parent.mkdir(parents=True, exist_ok=True)
                    h, w = cam_shape[cam]
                    video_writers[cam] = cv2.VideoWriter(
                        str(vpath), cv2.VideoWriter_fourcc(*FOURCC), float(fps), (w, h)
                    )
                    video_frames[cam] = 0
                for frame in frames:
                    video_writers[cam].write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
                from_ts = video_frames[cam] / fps
                video_frames[cam] += T
                row[f"videos/{key}/chunk_index"] = vchunk
                row[f"videos/{key}/file_index"] = vfile
                row[f"videos/{key}/from_timestamp"] = float(from_ts)
                row[f"videos/{key}/to_timestamp"] = float(from_ts + T / fps)
                # image stats on a subsample (every ~10th frame, every 4th pixel), as LeRobot does
                sub = frames[:: max(1, T // 10), ::4, ::4].reshape(-1, 3).astype(np.float64) / 255
                image_stats[cam].add(sub)
                ep_stats = _Stats()
                ep_stats.add(sub)
                for k, v in ep_stats.to_dict().items():
                    row[f"stats/{key}/{k}"] = _image_stat(k, v)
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
                stats[key].add(arr)
                ep_stats = _Stats()
                ep_stats.add(arr)
                for k, v in ep_stats.to_dict().items():
                    row[f"stats/{key}/{k}"] = v
            ep_rows.append(row)
            global_index += T
            records.append({**ep.record, "episode_index": ep_index})
    finally:
        if data_writer is not None:
            data_writer.close()
        for w in video_writers.values():
            w.release()
    if not records:
        return records

    meta = root / "meta"
    episodes_file = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    episodes_file.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(ep_rows), episodes_file)
    tasks = pd.DataFrame({"task_index": [0]}, index=pd.Index([TASK], name="task"))
    tasks.to_parquet(meta / "tasks.parquet")

    features: dict[str, Any] = {
        "observation.state": {"dtype": "float32", "shape": [16], "names": ARM_NAMES},
        "action": {"dtype": "float32", "shape": [16], "names": ARM_NAMES},
        "observation.particles": {
            "dtype": "float32",
            "shape": [n_particles, 3],
            "names": ["particle", "xyz"],
        },
    }
    for cam in cams or []:
        h, w = cam_shape[cam]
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
                "video.fps": fps,
                "video.channels": 3,
                "has_audio": False,
            },
        }
    features.update(
        {
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
            "task_index": {"dtype": "int64", "shape": [1], "names": None},
        }
    )
    info = {
        "codebase_version": LEROBOT_VERSION,
        "robot_type": "bimanual_ee_pose",
        "total_episodes": len(records),
        "total_frames": int(global_index),
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILE_MB,
        "video_files_size_in_mb": VIDEO_FILE_MB,
        "fps": fps,
        "splits": {k: f"{a}:{b}" for k, (a, b) in split_ranges.items()},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if cams else None,
        "features": features,
    }
    atomic_write_json(meta / "info.json", info)
    all_stats = {k: s.to_dict() for k, s in stats.items()}
    for cam, s in image_stats.items():
        all_stats[f"observation.images.{cam}"] = {
            k: _image_stat(k, v) for k, v in s.to_dict().items()
        }
    atomic_write_json(meta / "stats.json", all_stats)
    return records


def _image_stat(name: str, value: list) -> list:
    """LeRobot keeps per-channel image stats with shape (3, 1, 1); count stays (1,)."""
    if name == "count":
        return value
    return [[[float(v)]] for v in value]
