"""Training samples for ACT: (state at t, proprio at t, actions t..t+k-1, padding mask).

Semantics (docs/ARCHITECTURE.md): proprio at t = poses[t]; action at t = poses[t+1] (the last
frame repeats); a chunk from t is actions[t : t+k], padded past the demo's end. The state is the
rope at frame t from the derived sim playback (particle policy) or the wrist frames at t (+ the
wrist depth at t for rgbd, millimetres as stored, bit-exact).

Demos are read once into `DemoArrays` (from a core.data Dataset, or from an NPZ written by
`save_npz`, so training runs where core.data's heavy dependencies are absent); `ChunkDataset`
keeps every array in one tensor per kind on a device and gathers batches by index.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from core.data.conventions import actions_from_poses
from core.data.polyline import resample_polyline
from core.sim.derived import read_playback_particles


class PolicyDataError(ValueError):
    """A demo or an array file cannot be used for policy training (names the file/demo)."""


@dataclass
class DemoArrays:
    """The arrays of one demo that a policy needs."""

    demo_id: str
    split: str
    rope_id: str
    poses: np.ndarray  # (T, 16) float32
    particles: np.ndarray | None = None  # (T, N, 3) float32
    frames: dict[str, np.ndarray] = field(default_factory=dict)  # cam -> (T, H, W, 3) uint8
    videos: dict[str, bytes] = field(default_factory=dict)  # cam -> MP4 bytes (not decoded)
    depth: dict[str, np.ndarray] = field(default_factory=dict)  # cam -> (T, H, W) uint16 mm
    # closed-loop evaluation: the rope the twin starts from (latest revision or perception)
    start_particles: np.ndarray | None = None  # (M, 3) float64
    rope_params: dict | None = None  # core.data.rope_params.RopeParams.to_dict() of rope_id

    @property
    def n_frames(self) -> int:
        return int(self.poses.shape[0])

    def actions(self) -> np.ndarray:
        """(T, 16) ALOHA-style actions (core.data.conventions.actions_from_poses)."""
        poses = np.asarray(self.poses)
        if poses.ndim != 2 or poses.shape[0] < 1:
            raise PolicyDataError(f"poses must be (T, D) with T >= 1, got {poses.shape}")
        return actions_from_poses(poses)


def chunk_indices(n_frames: int, t: int, chunk_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices into actions for the chunk from t (clamped at the end) and its padding mask."""
    steps = t + np.arange(chunk_size)
    return np.minimum(steps, n_frames - 1), steps >= n_frames


def all_chunk_indices(n_frames: int, chunk_size: int) -> tuple[np.ndarray, np.ndarray]:
    """`chunk_indices` for every t at once: (T, k) indices into actions and (T, k) padding."""
    steps = np.arange(n_frames)[:, None] + np.arange(chunk_size)[None, :]
    return np.minimum(steps, n_frames - 1), steps >= n_frames


def resize_frames(frames: np.ndarray, height: int, width: int) -> np.ndarray:
    """(T, H, W, 3) frames resized to (height, width) with area interpolation (as is if equal)."""
    if frames.shape[1:3] == (height, width):
        return frames
    import cv2

    return np.stack(
        [cv2.resize(f, (width, height), interpolation=cv2.INTER_AREA) for f in frames], axis=0
    )


def resize_depth(depth: np.ndarray, height: int, width: int) -> np.ndarray:
    """(T, H, W) depth resized to (height, width) by nearest neighbour (no mixing with the
    0 = no-measurement pixels; as is if equal)."""
    h, w = depth.shape[1:3]
    if (h, w) == (height, width):
        return depth
    rows = np.minimum((np.arange(height) * h) // height, h - 1)  # numpy only: no OpenCV needed
    cols = np.minimum((np.arange(width) * w) // width, w - 1)
    return np.ascontiguousarray(depth[:, rows][:, :, cols])


def resample_particles(particles: np.ndarray, n: int) -> np.ndarray:
    """Arc-length resample each frame's ordered chain to n points (index = rope fraction)."""
    out = np.empty((particles.shape[0], n, 3), dtype=np.float32)
    for t, chain in enumerate(particles):
        out[t] = resample_polyline(chain, n)
    return out


def _warn_if_stale(demo) -> None:
    """Warn when the playback was made from an older revision than the latest correction."""
    import warnings

    latest = demo.revisions().latest_number()
    made_from = demo.provenance().get("playback", {}).get("revision")
    if latest is not None and made_from != latest:
        warnings.warn(
            f"{demo.path}: derived playback is from revision {made_from}, the latest is {latest}; "
            "re-run `ropetwin process` to train on the corrected state",
            stacklevel=3,
        )


def load_demo_arrays(
    dataset_path: str | Path,
    splits: Sequence[str],
    *,
    particles: bool,
    cameras: Sequence[str] = (),
    image_size: tuple[int, int] | None = None,
    n_particles: int = 100,
    progress: bool = False,
    video_bytes: bool = False,
    particle_source: str = "playback",
    skip_missing: bool = False,
    skipped: list[str] | None = None,
    depth: bool = False,
    start_states: bool = False,
) -> list[DemoArrays]:
    """Read the demos of `splits` from a core.data Dataset (poses, playback particles, frames).

    With `video_bytes` the wrist MP4s are kept encoded (`DemoArrays.videos`), e.g. to carry a
    dataset in an NPZ that is decoded where it is used. `particle_source` "playback" (the sim
    replay of the latest revision, the default) or "ground_truth" (a synthetic demo's true rope,
    ground_truth/world_particles.npy, arc-length resampled to `n_particles`). With
    `skip_missing`, demos without particles are left out (their ids appended to `skipped`)
    instead of raising. `depth` reads the wrist depth of `cameras` too (validated: a bad file
    is a DemoFormatError naming it); `start_states` keeps each demo's start rope and rope
    parameters (what a closed-loop rollout in the twin needs).
    """
    if particle_source not in ("playback", "ground_truth"):
        raise ValueError(f"particle_source must be playback or ground_truth, not {particle_source}")
    from core.data.store import Dataset

    ds = Dataset.open(dataset_path)
    infos = [i for i in ds.list_demos() if i.split in set(splits)]
    if not infos:
        raise PolicyDataError(f"{dataset_path}: no demos in split(s) {list(splits)}")
    iterator = infos
    if progress:
        from tqdm import tqdm

        iterator = tqdm(infos, desc="loading demos", unit="demo")
    out = []
    for info in iterator:
        demo = ds.demo(info.id)
        poses = np.asarray(demo.poses(), dtype=np.float32)
        arr = DemoArrays(info.id, info.split, info.rope_id, poses)
        if start_states:
            from core.perception.derived import initial_particles

            arr.start_particles = np.asarray(initial_particles(demo), dtype=np.float64)
            arr.rope_params = demo.rope_params().to_dict()
        if particles and particle_source == "ground_truth":
            raw = demo.ground_truth("world_particles")
            if raw is None:
                raise PolicyDataError(f"{demo.path}: no ground_truth/world_particles.npy")
        elif particles:
            raw = read_playback_particles(demo)
            if raw is None and skip_missing:
                if skipped is not None:
                    skipped.append(info.id)
                continue
            if raw is None:
                raise PolicyDataError(
                    f"{demo.path}: no derived/playback.npz; run `ropetwin process {dataset_path}`"
                )
            _warn_if_stale(demo)
        if particles:
            p = np.asarray(raw, dtype=np.float32)
            if p.shape[0] != poses.shape[0]:
                raise PolicyDataError(
                    f"{demo.path}: playback has {p.shape[0]} frames, teleop {poses.shape[0]}"
                )
            arr.particles = p if p.shape[1] == n_particles else resample_particles(p, n_particles)
        for cam in cameras if depth else ():
            d = demo.wrist_depth(cam)
            if d.shape[0] != poses.shape[0]:
                raise PolicyDataError(
                    f"{demo.wrist_depth_path(cam)}: {d.shape[0]} depth frames, "
                    f"teleop {poses.shape[0]}"
                )
            arr.depth[cam] = d if image_size is None else resize_depth(d, *image_size)
        for cam in cameras:
            if video_bytes:
                from core.data.video import video_info

                n = video_info(demo.wrist_path(cam))[0]
                if n != poses.shape[0]:
                    raise PolicyDataError(
                        f"{demo.path}: wrist/{cam} has {n} frames, teleop {poses.shape[0]}"
                    )
                arr.videos[cam] = demo.wrist_path(cam).read_bytes()
                continue
            frames = np.asarray(demo.wrist_frames(cam), dtype=np.uint8)
            if frames.shape[0] != poses.shape[0]:
                raise PolicyDataError(
                    f"{demo.path}: wrist/{cam} has {frames.shape[0]} frames, "
                    f"teleop {poses.shape[0]}"
                )
            if image_size is not None:
                frames = resize_frames(frames, *image_size)
            arr.frames[cam] = frames
        out.append(arr)
    return out


def save_npz(path: str | Path, demos: Sequence[DemoArrays], meta: dict | None = None) -> None:
    """Write demos into one compressed NPZ (atomically); `load_npz` reads it without core.data."""
    import io

    from core.data.atomic import atomic_write_bytes

    if not demos:
        raise PolicyDataError("no demos to save")
    arrays: dict[str, np.ndarray] = {
        "demo_ids": np.array([d.demo_id for d in demos]),
        "splits": np.array([d.split for d in demos]),
        "rope_ids": np.array([d.rope_id for d in demos]),
        "lengths": np.array([d.n_frames for d in demos], dtype=np.int64),
        "poses": np.concatenate([d.poses for d in demos]).astype(np.float32),
        "meta_json": np.array(json.dumps(meta or {})),
    }
    if all(d.particles is not None for d in demos):
        arrays["particles"] = np.concatenate([d.particles for d in demos]).astype(np.float32)
    cams = sorted(set.intersection(*(set(d.frames) for d in demos)))
    for cam in cams:
        arrays[f"frames_{cam}"] = np.concatenate([d.frames[cam] for d in demos])
    for cam in sorted(set.intersection(*(set(d.depth) for d in demos))):
        arrays[f"depth_{cam}"] = np.concatenate([d.depth[cam] for d in demos]).astype(np.uint16)
    ropes = {}
    for i, d in enumerate(demos):
        for cam, data in d.videos.items():
            arrays[f"video_{cam}_{i}"] = np.frombuffer(data, dtype=np.uint8)
        if d.start_particles is not None:
            arrays[f"start_{i}"] = np.asarray(d.start_particles, dtype=np.float64)
        if d.rope_params is not None:
            ropes[d.rope_id] = d.rope_params
    if ropes:
        arrays["ropes_json"] = np.array(json.dumps(ropes))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def read_npz_meta(path: str | Path) -> dict:
    """The `meta` dict stored by `save_npz` (e.g. where the particles came from)."""
    with np.load(Path(path), allow_pickle=False) as z:
        return json.loads(str(z["meta_json"])) if "meta_json" in z else {}


def load_npz(
    path: str | Path,
    splits: Sequence[str] | None = None,
    cameras: Sequence[str] | None = None,
    depth: bool = True,
    keep_videos: bool = False,
) -> list[DemoArrays]:
    """Read demos written by `save_npz`, optionally only those of `splits`.

    Encoded wrist videos are decoded for `cameras` (None = every camera, () = none); the
    wrist depth arrays are read when `depth`. A camera not decoded keeps its MP4 bytes in
    `DemoArrays.videos` (save_npz writes it back as it was), and with `keep_videos` every
    camera does (what a chunk series' fingerprint reads, core.policy.series).
    """
    p = Path(path)
    if not p.is_file():
        raise PolicyDataError(f"{p}: array file not found")
    with np.load(p, allow_pickle=False) as z:
        for key in ("demo_ids", "splits", "rope_ids", "lengths", "poses"):
            if key not in z:
                raise PolicyDataError(f"{p}: missing array {key!r}")
        lengths = z["lengths"]
        bounds = np.concatenate(([0], np.cumsum(lengths)))
        keep = [i for i, s in enumerate(z["splits"]) if splits is None or str(s) in set(splits)]
        poses = z["poses"]
        parts = z["particles"] if "particles" in z else None
        frames = {k[len("frames_") :]: z[k] for k in z.files if k.startswith("frames_")}
        depths = {k[len("depth_") :]: z[k] for k in z.files if depth and k.startswith("depth_")}
        for cam, arr in depths.items():
            if arr.dtype != np.uint16 or arr.ndim != 3 or arr.shape[0] != bounds[-1]:
                raise PolicyDataError(
                    f"{p}: depth_{cam} must be (frames, H, W) uint16 mm with {bounds[-1]} "
                    f"frames, got {arr.shape} {arr.dtype}"
                )
        ropes = json.loads(str(z["ropes_json"])) if "ropes_json" in z else {}
        videos: dict[int, dict[str, bytes]] = {}
        for key in z.files:
            if key.startswith("video_"):
                cam, index = key[len("video_") :].rsplit("_", 1)
                videos.setdefault(int(index), {})[cam] = z[key].tobytes()
        out = []
        for i in keep:
            a, b = bounds[i], bounds[i + 1]
            d = DemoArrays(
                str(z["demo_ids"][i]),
                str(z["splits"][i]),
                str(z["rope_ids"][i]),
                poses[a:b],
                None if parts is None else parts[a:b],
                {cam: f[a:b] for cam, f in frames.items()},
                depth={cam: f[a:b] for cam, f in depths.items()},
                rope_params=ropes.get(str(z["rope_ids"][i])),
            )
            if f"start_{i}" in z:
                d.start_particles = z[f"start_{i}"]
            for cam, data in videos.get(i, {}).items():
                if keep_videos or (
                    cam not in d.frames and cameras is not None and cam not in cameras
                ):
                    d.videos[cam] = data
                if cam not in d.frames and (cameras is None or cam in cameras):
                    d.frames[cam] = _decode_mp4(data, f"{p} (video_{cam}_{i})")
                    if d.frames[cam].shape[0] != d.n_frames:
                        raise PolicyDataError(
                            f"{p}: video_{cam}_{i} has {d.frames[cam].shape[0]} frames, "
                            f"poses {d.n_frames}"
                        )
            out.append(d)
    return out


def _decode_mp4(data: bytes, what: str) -> np.ndarray:
    """(T, H, W, 3) uint8 RGB frames from MP4 bytes, decoded in memory."""
    from core.data.video import read_mp4

    try:
        return read_mp4(data)
    except Exception as exc:
        raise PolicyDataError(f"{what}: cannot decode the video ({exc})") from None


def observation_kwargs(config) -> dict:
    """What `load_split` must read for an ACTConfig: particles, cameras, image size, depth."""
    images = config.uses_images
    return dict(
        particles=config.variant == "particles",
        cameras=tuple(config.cameras) if images else (),
        image_size=(config.image_height, config.image_width) if images else None,
        n_particles=config.n_particles,
        depth=config.uses_depth,
    )


def load_split(
    source: str | Path,
    splits: Sequence[str],
    *,
    particles: bool,
    cameras: Sequence[str] = (),
    image_size: tuple[int, int] | None = None,
    n_particles: int = 100,
    progress: bool = False,
    depth: bool = False,
) -> list[DemoArrays]:
    """Demos of `splits` from a dataset folder or an NPZ made by `save_npz` (`depth`: the
    wrist depth of `cameras` too)."""
    p = Path(source)
    if p.suffix == ".npz":
        demos = load_npz(p, splits, cameras=cameras, depth=depth)
        if not demos:
            raise PolicyDataError(f"{p}: no demos in split(s) {list(splits)}")
        for d in demos:
            if particles and d.particles is None:
                raise PolicyDataError(f"{p}: has no particles array")
            missing = [c for c in cameras if c not in d.frames]
            if missing:
                raise PolicyDataError(f"{p}: has no frames for camera(s) {missing}")
            missing = [c for c in cameras if depth and c not in d.depth]
            if missing:
                raise PolicyDataError(f"{p}: has no depth for camera(s) {missing}")
            if image_size is not None:
                d.frames = {c: resize_frames(d.frames[c], *image_size) for c in cameras}
                if depth:
                    d.depth = {c: resize_depth(d.depth[c], *image_size) for c in cameras}
        return demos
    return load_demo_arrays(
        p,
        splits,
        particles=particles,
        cameras=cameras,
        image_size=image_size,
        n_particles=n_particles,
        progress=progress,
        depth=depth,
    )


class ChunkDataset(torch.utils.data.Dataset):
    """Every (demo, t) sample of a set of demos; arrays stacked into tensors on one device."""

    def __init__(
        self,
        demos: Sequence[DemoArrays],
        chunk_size: int,
        variant: str,
        cameras: Sequence[str] = (),
        device: str | torch.device = "cpu",
    ) -> None:
        if not demos:
            raise PolicyDataError("ChunkDataset needs at least one demo")
        self.demos = list(demos)
        self.chunk_size = chunk_size
        self.variant = variant
        self.cameras = tuple(cameras)
        device = torch.device(device)
        lengths = [d.n_frames for d in demos]
        offsets = np.concatenate(([0], np.cumsum(lengths)[:-1]))
        act_idx, pad = zip(*(all_chunk_indices(n, chunk_size) for n in lengths), strict=True)
        self.offsets = offsets
        self.lengths = np.asarray(lengths)
        self.frame_idx = torch.as_tensor(np.arange(int(np.sum(lengths))), device=device)
        demo_off = np.repeat(offsets, lengths)[:, None]
        self.action_idx = torch.as_tensor(demo_off + np.concatenate(act_idx), device=device)
        self.is_pad = torch.as_tensor(np.concatenate(pad), device=device)
        self.poses = torch.as_tensor(np.concatenate([d.poses for d in demos]), device=device)
        self.actions = torch.as_tensor(np.concatenate([d.actions() for d in demos]), device=device)
        self.particles = None
        self.images = None
        self.depth = None
        if variant == "particles":
            if any(d.particles is None for d in demos):
                raise PolicyDataError("the particle variant needs particles for every demo")
            self.particles = torch.as_tensor(
                np.concatenate([d.particles for d in demos]), device=device
            )
        else:
            for d in demos:
                missing = [c for c in self.cameras if c not in d.frames]
                if missing:
                    raise PolicyDataError(f"demo {d.demo_id} has no wrist frames for {missing}")
            # (G, V, H, W, 3) uint8
            self.images = torch.as_tensor(
                np.stack(
                    [np.concatenate([d.frames[c] for d in demos]) for c in self.cameras], axis=1
                ),
                device=device,
            )
        if variant == "rgbd":
            for d in demos:
                missing = [c for c in self.cameras if c not in d.depth]
                if missing:
                    raise PolicyDataError(f"demo {d.demo_id} has no wrist depth for {missing}")
            # (G, V, H, W) int16 mm: beyond 32.767 m is clipped (the policy clips far below)
            mm = np.stack(
                [np.concatenate([d.depth[c] for d in demos]) for c in self.cameras], axis=1
            )
            self.depth = torch.as_tensor(np.minimum(mm, 32767).astype(np.int16), device=device)

    def __len__(self) -> int:
        return int(self.frame_idx.shape[0])

    def gather(self, idx: torch.Tensor) -> dict[str, torch.Tensor]:
        """A batch for sample indices `idx` (on the dataset's device)."""
        g = self.frame_idx[idx]
        batch = {
            "proprio": self.poses[g],
            "actions": self.actions[self.action_idx[idx]],
            "action_is_pad": self.is_pad[idx],
        }
        if self.particles is not None:
            batch["particles"] = self.particles[g]
        if self.images is not None:
            batch["images"] = self.images[g]
        if self.depth is not None:
            batch["depth"] = self.depth[g]
        return batch

    def __getitem__(self, j: int) -> dict[str, torch.Tensor]:
        batch = self.gather(torch.tensor([j], device=self.frame_idx.device))
        return {k: v[0] for k, v in batch.items()}

    def sample_index(self, demo_index: int, t: int) -> int:
        """Flat sample index of frame t of the demo_index-th demo."""
        if not 0 <= t < self.lengths[demo_index]:
            raise IndexError(f"frame {t} outside demo of {self.lengths[demo_index]} frames")
        return int(self.offsets[demo_index] + t)

    def to(self, device: str | torch.device) -> ChunkDataset:
        for name in (
            "frame_idx",
            "action_idx",
            "is_pad",
            "poses",
            "actions",
            "particles",
            "images",
            "depth",
        ):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, value.to(device))
        return self


def training_stats(
    demos: Sequence[DemoArrays],
    min_std: float,
    with_particles: bool,
    depth_cameras: Sequence[str] = (),
    depth_max_m: float = 2.0,
    depth_every: int = 10,
) -> dict:
    """Z-score statistics from the training demos (proprio, actions, particles; the depth of
    `depth_cameras`, every `depth_every`-th frame, in clipped metres)."""
    from core.policy.normalize import compute_stats, depth_metres

    proprio = np.concatenate([d.poses for d in demos])
    actions = np.concatenate([d.actions() for d in demos])
    parts = np.concatenate([d.particles for d in demos]) if with_particles else None
    depth = None
    if depth_cameras:
        depth = np.concatenate(
            [
                depth_metres(d.depth[c][::depth_every], depth_max_m)
                for d in demos
                for c in depth_cameras
            ]
        )
    return compute_stats(proprio, actions, parts, min_std, depth)
