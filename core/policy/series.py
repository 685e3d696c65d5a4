"""A run's chunk series on a demo: the (k, 16) chunk it predicts at every frame, the L1 at the
end of each chunk against the human's, and each frame's inference time.

The series is computed from the frame a person is looking at outwards (`focus`), so the frames
near it show first; `SeriesInputs` is what the policy reads of a demo plus a fingerprint of it
(`key`), which is how a stored series (core.policy.series_store) is known to still be valid.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.data.conventions import actions_from_poses

SeriesFn = Callable[["ChunkSeries"], None]


@dataclass
class ChunkSeries:
    """One run's predictions on one demo: chunks (T, k, 16), L1 at chunk end (T,), ms (T,).

    While it is being computed, only the frames where `have` is True hold values (the rest are
    zeros): the Compare tab shows those at once instead of waiting for the whole demo.
    `origin` says where it came from: "computed" here, or "stored" (read from the run folder).
    """

    run: str
    variant: str
    chunks: np.ndarray
    l1_end: np.ndarray
    infer_ms: np.ndarray
    have: np.ndarray | None = None  # (T,) bool; None: every frame is computed
    origin: str = "computed"

    @property
    def done(self) -> int:
        """How many frames are computed."""
        return len(self.chunks) if self.have is None else int(np.count_nonzero(self.have))

    @property
    def chunk_size(self) -> int:
        """k: the run's own chunk length (its ACTConfig.chunk_size)."""
        return int(self.chunks.shape[1])

    @property
    def complete(self) -> bool:
        return self.done == len(self.chunks)

    @property
    def nbytes(self) -> int:
        """Memory held by the arrays (what a memory-bounded cache counts)."""
        extra = 0 if self.have is None else self.have.nbytes
        return int(self.chunks.nbytes + self.l1_end.nbytes + self.infer_ms.nbytes + extra)

    def has(self, t: int) -> bool:
        return 0 <= t < len(self.chunks) and (self.have is None or bool(self.have[t]))

    def chunk_at(self, t: int) -> np.ndarray | None:
        """The (k, 16) chunk predicted at frame t, or None while it is not computed yet."""
        t = min(t, len(self.chunks) - 1)
        return self.chunks[t] if self.has(t) else None

    def numbers(self) -> dict[str, float]:
        """The demo's numbers (so far): L1 at k from the initial state (x1e-3; NaN until frame
        0 is computed), its mean over the computed frames, inference ms."""
        sel = slice(None) if self.have is None or not self.have.any() else self.have
        return {
            "l1_k_initial_e3": float(self.l1_end[0] * 1e3) if self.has(0) else float("nan"),
            "l1_k_mean_e3": float(np.mean(self.l1_end[sel]) * 1e3),
            "infer_ms_mean": float(np.mean(self.infer_ms[sel])),
            "infer_ms_std": float(np.std(self.infer_ms[sel])),
        }


def human_chunks(poses: np.ndarray, k: int) -> np.ndarray:
    """(T, k, 16): the human's chunk from every frame, actions[t : t+k] (the conventions'
    action shift), padded with the last action past the end; built once, not per frame."""
    actions = actions_from_poses(np.asarray(poses))
    n = len(actions)
    idx = np.minimum(np.arange(n)[:, None] + np.arange(k)[None, :], n - 1)
    return actions[idx]


def human_chunk(poses: np.ndarray, t: int, k: int) -> np.ndarray:
    """The human's (k, 16) chunk from frame t (see `human_chunks`)."""
    actions = actions_from_poses(np.asarray(poses))
    return actions[np.minimum(np.arange(t, t + k), len(actions) - 1)]


def l1_end_of_chunk(chunk: np.ndarray, poses: np.ndarray, t: int) -> float:
    """Mean absolute error over the 16 values between the chunk's last action and the human's
    (the last action of the human's chunk from t of the same length)."""
    target = human_chunk(poses, t, len(chunk))[-1]
    return float(np.mean(np.abs(np.asarray(chunk[-1], dtype=np.float64) - target)))


def l1_end_series(chunks: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(T,) `l1_end_of_chunk` at every frame of (T, k, 16) chunks, in one vectorised pass."""
    k = chunks.shape[1]
    actions = actions_from_poses(np.asarray(poses))
    target = actions[np.minimum(np.arange(len(chunks)) + k - 1, len(actions) - 1)]
    return np.mean(np.abs(np.asarray(chunks[:, -1], np.float64) - target), axis=-1)


@dataclass
class SeriesInputs:
    """What a run reads of one demo: poses, and the rope (particles) or the wrist frames.

    `key` fingerprints exactly these inputs: for a particle policy the poses and the rope of
    the playback (so a new revision's playback changes it), for a vision policy the poses and
    the wrist MP4s' bytes (a correction does not change what the cameras saw, so a vision
    series stays valid across revisions). Frames are decoded only when a series is computed.
    """

    demo_id: str
    variant: str
    poses: np.ndarray  # (T, 16) as stored (float64 from a Demo); the policy gets float32
    key: str
    particles: np.ndarray | None = None  # (T, N, 3) float32, the particle variant
    load_frames: Callable[[], Mapping[str, np.ndarray]] | None = None  # cam -> (T, H, W, 3)
    load_depth: Callable[[], Mapping[str, np.ndarray]] | None = None  # cam -> (T, H, W) mm
    revision: int | None = None  # the revision the inputs come from, where known
    _frames: Mapping[str, np.ndarray] | None = field(default=None, repr=False)
    _depth: Mapping[str, np.ndarray] | None = field(default=None, repr=False)

    @property
    def n_frames(self) -> int:
        return int(self.poses.shape[0])

    def frames(self) -> Mapping[str, np.ndarray]:
        if self._frames is None:
            if self.load_frames is None:
                raise ValueError(f"demo {self.demo_id}: no wrist frames for a vision policy")
            self._frames = self.load_frames()
        return self._frames

    def depth(self) -> Mapping[str, np.ndarray]:
        if self._depth is None:
            if self.load_depth is None:
                raise ValueError(f"demo {self.demo_id}: no wrist depth for an rgbd policy")
            self._depth = self.load_depth()
        return self._depth

    def release(self) -> None:
        """Drop the decoded frames (a long demo's are gigabytes); `frames()` decodes again."""
        self._frames = None
        self._depth = None


def _digest(*parts: bytes | str) -> str:
    h = hashlib.sha256()
    for p in parts:
        b = p.encode() if isinstance(p, str) else p
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


def particles_key(poses: np.ndarray, particles: np.ndarray) -> str:
    """Fingerprint of a particle policy's inputs (float32 poses and rope, as the policy sees)."""
    p = np.ascontiguousarray(poses, np.float32)
    r = np.ascontiguousarray(particles, np.float32)
    return _digest("particles", str(p.shape), p.tobytes(), str(r.shape), r.tobytes())


def vision_key(
    poses: np.ndarray, videos: Mapping[str, bytes], depth: Mapping[str, bytes] | None = None
) -> str:
    """Fingerprint of a vision policy's inputs: float32 poses and each camera's MP4 bytes (and,
    for an rgbd policy, each camera's depth bytes)."""
    p = np.ascontiguousarray(poses, np.float32)
    parts: list[bytes | str] = ["vision", str(p.shape), p.tobytes()]
    for cam in sorted(videos):
        parts += [cam, hashlib.sha256(videos[cam]).hexdigest()]
    for cam in sorted(depth or {}):
        parts += [f"depth:{cam}", hashlib.sha256(depth[cam]).hexdigest()]
    return _digest(*parts)


def _depth_file_bytes(folder: Any) -> bytes:
    """Every depth frame file of a folder, in order (what the depth key reads)."""
    return b"".join(f.read_bytes() for f in sorted(folder.glob("*.png")))


def inputs_from_demo(config: Any, demo: Any, particles: np.ndarray | None = None) -> SeriesInputs:
    """A core.data Demo's inputs for a run with `config` (an ACTConfig).

    `particles` (T, N, 3) is the rope to read (a given revision's playback); by default the
    demo's derived playback, i.e. its latest revision's once processed.
    """
    from core.policy.dataset import resample_particles, resize_frames

    demo_id = demo.path.name
    poses = np.asarray(demo.poses())
    latest = demo.revisions().latest_number()
    if config.variant == "particles":
        revision = latest
        if particles is None:
            from core.sim.derived import read_playback_particles

            particles = read_playback_particles(demo)
            revision = demo.provenance().get("playback", {}).get("revision")
            if particles is None:
                raise ValueError(f"{demo.path}: no derived/playback.npz; run `ropetwin process`")
        parts = np.asarray(particles, np.float32)
        if len(parts) != len(poses):
            raise ValueError(f"{demo.path}: playback has {len(parts)} frames, teleop {len(poses)}")
        if parts.shape[1] != config.n_particles:
            parts = resample_particles(parts, config.n_particles)
        key = particles_key(poses, parts)
        return SeriesInputs(demo_id, "particles", poses, key, particles=parts, revision=revision)
    cams = tuple(config.cameras)
    missing = [c for c in cams if not demo.wrist_path(c).is_file()]
    if missing:
        raise ValueError(f"{demo.path}: no wrist video for camera(s) {missing}")
    depth = None
    if config.uses_depth:
        depth = {c: _depth_file_bytes(demo.wrist_depth_path(c)) for c in cams}
    key = vision_key(poses, {c: demo.wrist_path(c).read_bytes() for c in cams}, depth)
    h, w = config.image_height, config.image_width

    def load() -> dict[str, np.ndarray]:
        return {c: resize_frames(np.asarray(demo.wrist_frames(c), np.uint8), h, w) for c in cams}

    def load_depth() -> dict[str, np.ndarray]:
        from core.policy.dataset import resize_depth

        return {c: resize_depth(demo.wrist_depth(c), h, w) for c in cams}

    return SeriesInputs(
        demo_id,
        config.variant,
        poses,
        key,
        load_frames=load,
        load_depth=load_depth if config.uses_depth else None,
        revision=latest,
    )


def inputs_from_arrays(config: Any, arrays: Any) -> SeriesInputs:
    """A core.policy.dataset DemoArrays' inputs (e.g. read from a policy-arrays NPZ).

    Its key equals `inputs_from_demo`'s for the same demo when the NPZ carries the particles
    as played back and the wrist MP4s as stored (policy-arrays' default `--mp4`); decoded
    frames get a key of their own (the inspector then recomputes that series).
    """
    from core.policy.dataset import resample_particles, resize_frames

    poses = np.asarray(arrays.poses)
    if config.variant == "particles":
        if arrays.particles is None:
            raise ValueError(f"demo {arrays.demo_id}: no particles for a particle policy")
        parts = np.asarray(arrays.particles, np.float32)
        if parts.shape[1] != config.n_particles:
            parts = resample_particles(parts, config.n_particles)
        key = particles_key(poses, parts)
        return SeriesInputs(arrays.demo_id, "particles", poses, key, particles=parts)
    cams = tuple(config.cameras)
    missing = [c for c in cams if c not in arrays.frames and c not in arrays.videos]
    if missing:
        raise ValueError(f"demo {arrays.demo_id}: no wrist frames for camera(s) {missing}")
    depth_bytes = None
    if config.uses_depth:
        lacking = [c for c in cams if c not in arrays.depth]
        if lacking:
            raise ValueError(f"demo {arrays.demo_id}: no wrist depth for camera(s) {lacking}")
        depth_bytes = {c: np.ascontiguousarray(arrays.depth[c]).tobytes() for c in cams}
    if all(c in arrays.videos for c in cams):
        key = vision_key(poses, {c: arrays.videos[c] for c in cams}, depth_bytes)
    else:
        frames = {c: np.ascontiguousarray(arrays.frames[c]) for c in cams}
        key = _digest(
            "vision-frames",
            poses.astype(np.float32).tobytes(),
            *(frames[c].tobytes() for c in cams),
            *(depth_bytes[c] for c in sorted(depth_bytes or {})),
        )

    def load() -> dict[str, np.ndarray]:
        from core.policy.dataset import _decode_mp4

        h, w = config.image_height, config.image_width
        out = {}
        for c in cams:
            f = arrays.frames.get(c)
            if f is None:
                f = _decode_mp4(arrays.videos[c], f"demo {arrays.demo_id} wrist/{c}")
            out[c] = resize_frames(np.asarray(f, np.uint8), h, w)
        return out

    def load_depth() -> dict[str, np.ndarray]:
        from core.policy.dataset import resize_depth

        h, w = config.image_height, config.image_width
        return {c: resize_depth(np.asarray(arrays.depth[c]), h, w) for c in cams}

    return SeriesInputs(
        arrays.demo_id,
        config.variant,
        poses,
        key,
        load_frames=load,
        load_depth=load_depth if config.uses_depth else None,
    )


def predict_frames(run: Any, inputs: SeriesInputs, frames: np.ndarray) -> np.ndarray:
    """(len(frames), k, 16) float32 chunks at `frames` in one forward pass of a PolicyRun."""
    import torch

    dev = run.device
    inp = {"proprio": torch.as_tensor(inputs.poses[frames], dtype=torch.float32, device=dev)}
    if inputs.variant == "particles":
        inp["particles"] = torch.as_tensor(inputs.particles[frames], device=dev)
    else:
        fr = inputs.frames()
        cams = [fr[c][frames] for c in run.config.cameras]
        inp["images"] = torch.as_tensor(np.stack(cams, axis=1), device=dev)
        if run.config.uses_depth:
            dp = inputs.depth()
            d = np.stack([dp[c][frames] for c in run.config.cameras], axis=1)
            inp["depth"] = torch.as_tensor(d.astype(np.float32), device=dev)
    with torch.no_grad():
        return run.policy.predict(**inp).float().cpu().numpy()


def default_batch_size(config: Any, device: Any = "cpu") -> int:
    """Frames per forward pass: 64 on a GPU; on the CPU 16, except 1 for a vision policy on
    large images (its ResNet on 640x480 images is no faster batched on CPU:
    benchmarks/chunk_series_bench.py; small images, as the tiny sample runs', are)."""
    if str(device).startswith("cuda"):
        return 64
    large = config.variant != "particles" and config.image_height * config.image_width >= 240 * 320
    return 1 if large else 16


def next_frames(have: np.ndarray, focus: int, n: int) -> np.ndarray:
    """The `n` frames not yet computed that are nearest `focus` (ties: the earlier), sorted."""
    todo = np.flatnonzero(~have)
    order = np.argsort(np.abs(todo - focus), kind="stable")
    return np.sort(todo[order[:n]])


def compute_series(
    run: Any,
    run_name: str,
    inputs: Any,
    progress: Callable[..., None] | None = None,
    batch_size: int | None = None,
    on_partial: SeriesFn | None = None,
    partial_every_s: float = 1.0,
    focus: int | Callable[[], int] = 0,
) -> ChunkSeries:
    """The chunk at every frame of a demo (the policy sees that frame's observation).

    `inputs` is a SeriesInputs (or a core.data Demo, read with `inputs_from_demo`). Frames are
    computed nearest `focus` first (a frame, or a callable read before each batch: the frame
    being viewed now), `batch_size` frames per forward pass; `infer_ms` is each frame's share
    of its batch's time. `on_partial` gets the series so far after the first batch, then
    every `partial_every_s`.
    """
    if not isinstance(inputs, SeriesInputs):
        inputs = inputs_from_demo(run.config, inputs)
    variant = inputs.variant
    batch_size = batch_size or default_batch_size(run.config, run.device)
    n = inputs.n_frames
    if n == 0:
        raise ValueError(f"demo {inputs.demo_id}: the demo has no frames")
    where = focus if callable(focus) else (lambda: int(focus))
    k = int(run.config.chunk_size)
    chunks = np.zeros((n, k, 16), np.float32)
    ms = np.zeros(n)
    have = np.zeros(n, bool)
    predict_frames(run, inputs, np.array([0]))  # warm-up (first call builds caches)
    last_partial = -np.inf
    while not have.all():
        frames = next_frames(have, int(np.clip(where(), 0, n - 1)), batch_size)
        t0 = time.perf_counter()
        chunks[frames] = predict_frames(run, inputs, frames)
        ms[frames] = (time.perf_counter() - t0) * 1e3 / len(frames)
        have[frames] = True
        done = int(np.count_nonzero(have))
        if progress is not None:
            progress(done / n, f"chunk {done}/{n}")
        now = time.monotonic()
        if on_partial is not None and done < n and now - last_partial >= partial_every_s:
            last_partial = now
            l1 = np.where(have, l1_end_series(chunks, inputs.poses), 0.0)
            on_partial(ChunkSeries(run_name, variant, chunks.copy(), l1, ms.copy(), have.copy()))
    return ChunkSeries(run_name, variant, chunks, l1_end_series(chunks, inputs.poses), ms)
