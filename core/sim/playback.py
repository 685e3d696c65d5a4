"""Replay a recorded bimanual trajectory on a rope state: one rope (CPU/GPU) or many in parallel.

`particles[t]` is the rope at frame t with the grippers at `poses[t]`; `particles[0]` is the
settled initial state (grippers placed at `poses[0]` before the settle, see ARCHITECTURE.md).
"""

from __future__ import annotations

import io
import os
import threading
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from core.data.atomic import atomic_write_bytes
from core.data.conventions import FPS
from core.data.rope_params import RopeParams
from core.sim.validation import validate_particles, validate_poses

# [s] a re-seeded rope resolves its contacts (grippers still) before its frame is recorded: one
# frame. Longer moves it away from the observation it was seeded at (a rope seen mid-drag is not
# at rest): 0.2 s put the twin 6.1-8.8 mm from the world rope where 1 frame gives 4.3-6.3 mm
# (benchmarks/reground_settle_bench.py).
REGROUND_SETTLE = 1 / FPS
# A playback hands its frames so far to `on_frames` every this many frames (a third of a
# second of the demo): often enough to watch a playback arrive, cheap (views, no copies).
FRAMES_EVERY = 10
# [m] a particle this far from where its rope started has left any table-top rig: the rope
# exploded (finite numbers, e.g. launched by an interpenetrating start) and counts as diverged.
FLEW_AWAY_M = 3.0


class SimulationDiverged(RuntimeError):
    """A batch's rope left finite numbers (or flew FLEW_AWAY_M off) at `frame`; `ropes` are
    their indices in the batch."""

    def __init__(self, frame: int, ropes: Sequence[int], why: str = "") -> None:
        self.frame = int(frame)
        self.ropes = [int(r) for r in ropes]
        super().__init__(f"simulation diverged at frame {frame} (ropes {self.ropes[:10]}){why}")


@dataclass
class PlaybackResult:
    """Per-frame rope particles and gripper states of one played-back trajectory."""

    particles: np.ndarray  # (T, N, 3) float32
    gripper_poses: np.ndarray  # (T, 2, 7) float32, xyz + quaternion xyzw
    openness: np.ndarray  # (T, 2) float32, 1 = open
    grasped: np.ndarray  # (T, 2) bool

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write an .npz atomically (temp file + rename)."""
        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            particles=self.particles,
            gripper_poses=self.gripper_poses,
            openness=self.openness,
            grasped=self.grasped,
        )
        atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> PlaybackResult:
        """Read a file written by `save`; a missing or malformed array is a ValueError."""
        with np.load(path) as z:
            missing = [
                k for k in ("particles", "gripper_poses", "openness", "grasped") if k not in z
            ]
            if missing:
                raise ValueError(f"{path}: playback file lacks arrays {missing}")
            res = cls(
                particles=z["particles"].astype(np.float32),
                gripper_poses=z["gripper_poses"].astype(np.float32),
                openness=z["openness"].astype(np.float32),
                grasped=z["grasped"].astype(bool),
            )
        t = res.particles.shape[0]
        if (
            res.particles.ndim != 3
            or res.particles.shape[2] != 3
            or res.gripper_poses.shape != (t, 2, 7)
            or res.openness.shape != (t, 2)
            or res.grasped.shape != (t, 2)
        ):
            raise ValueError(f"{path}: inconsistent playback array shapes")
        return res

    def __len__(self) -> int:
        return int(self.particles.shape[0])


# Built sims kept warm between playbacks, per (device, ropes, particle count, options): building
# one and capturing its frame graph costs about a second; `RopeSim.reset` reuses it instead.
WARM_SIMS = 4
_warm: OrderedDict[str, list] = OrderedDict()
_warm_lock = threading.Lock()


def _sim_key(n: int, plist: Sequence[RopeParams], device: str, options: dict) -> str:
    return repr((str(device), n, tuple(plist), sorted(options.items())))


def _take_sim(starts: list[np.ndarray], plist: list[RopeParams], device: str, options: dict):
    """A warm sim reset to `starts` if one is idle, else a new one (and its pool key)."""
    from core.sim.rope import RopeSim

    key = _sim_key(starts[0].shape[0], plist, device, options)
    with _warm_lock:
        idle = _warm.get(key)
        sim = idle.pop() if idle else None
    if sim is None:
        return RopeSim(np.stack(starts), plist, device=device, **options), key
    sim.reset(np.stack(starts))
    return sim, key


def warm_up(n_points: int, params: RopeParams, device: str = "cpu", **sim_options) -> bool:
    """Build a sim for ropes of `n_points` with `params` and keep it warm, unless one is kept
    already: the next playback of such a rope (an inspector's first Apply) resets it instead of
    building and capturing one. True when a sim was built."""
    from core.sim.rope import RopeSim
    from core.sim.scenes import straight_layout

    key = _sim_key(n_points, [params], device, sim_options)
    with _warm_lock:
        if _warm.get(key):
            return False
    _give_back(
        key,
        RopeSim(straight_layout(params, n_points)[None], [params], device=device, **sim_options),
    )
    return True


def _give_back(key: str, sim) -> None:
    with _warm_lock:
        _warm.setdefault(key, []).append(sim)
        _warm.move_to_end(key)
        while sum(len(v) for v in _warm.values()) > WARM_SIMS:
            oldest = next(iter(_warm))
            _warm[oldest].pop(0)
            if not _warm[oldest]:
                del _warm[oldest]


def _check_trajectory(poses: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 16:
        raise ValueError(f"{what} must have shape (T, 16), got {arr.shape}")
    if arr.shape[0] < 1:
        raise ValueError(f"{what} has no frames")
    return validate_poses(arr, what)


def _check_reground(
    reground: Sequence[Mapping[int, np.ndarray] | None] | None, n: int, lengths: list[int]
) -> dict[int, dict[int, np.ndarray]]:
    """{frame: {world: rope (M, 3)}} from one {frame: rope} per world; frames in [1, T)."""
    if reground is None:
        return {}
    if len(reground) != n:
        raise ValueError(f"{len(reground)} reground maps for {n} ropes")
    seeds: dict[int, dict[int, np.ndarray]] = {}
    for w, frames in enumerate(reground):
        for f, rope in (frames or {}).items():
            if not 1 <= int(f) < lengths[w]:
                raise ValueError(
                    f"reground frame {f} of rope {w} outside [1, {lengths[w]}) (frame 0 is the "
                    "start: pass the rope as particles0)"
                )
            seeds.setdefault(int(f), {})[w] = validate_particles(rope, f"reground[{w}][{f}]")
    return seeds


def playback(
    particles0: np.ndarray,
    poses: np.ndarray,
    params: RopeParams,
    device: str = "cpu",
    settle_seconds: float = 0.5,
    progress: Callable[[int, int], None] | None = None,
    reground: Mapping[int, np.ndarray] | None = None,
    reground_settle: float = REGROUND_SETTLE,
    on_frames: Callable[[PlaybackResult], None] | None = None,
    frames_every: int = FRAMES_EVERY,
    **sim_options,
) -> PlaybackResult:
    """Play `poses` (T, 16) at 30 Hz on the rope `particles0` (N, 3); deterministic on CPU.

    `reground` {frame: rope (M, 3)} re-seeds the twin at each such frame from an observed rope
    (e.g. a later snapshot's), grasps kept, and lets it settle `reground_settle` seconds with
    the grippers still before that frame is recorded (core.sim.reground). `on_frames` is
    handed the frames simulated so far while it runs (as in `batch_playback`).
    """
    each = None if on_frames is None else (lambda parts: on_frames(parts[0]))
    res = batch_playback(
        [particles0],
        [poses],
        [params],
        device=device,
        settle_seconds=settle_seconds,
        progress=progress,
        reground=[reground] if reground else None,
        reground_settle=reground_settle,
        on_frames=each,
        frames_every=frames_every,
        **sim_options,
    )
    return res[0]


def batch_playback(
    particles0: Sequence[np.ndarray],
    poses: Sequence[np.ndarray],
    params: Sequence[RopeParams] | RopeParams,
    device: str = "cuda",
    settle_seconds: float = 0.5,
    progress: Callable[[int, int], None] | None = None,
    reground: Sequence[Mapping[int, np.ndarray] | None] | None = None,
    reground_settle: float = REGROUND_SETTLE,
    reuse: bool = True,
    on_frames: Callable[[list[PlaybackResult]], None] | None = None,
    frames_every: int = FRAMES_EVERY,
    **sim_options,
) -> list[PlaybackResult]:
    """Play many trajectories at once, one rope per Newton world (use a GPU for many).

    All ropes must have the same particle count; trajectories shorter than the longest hold
    their last frame (their results are cut back to their own length). `reground` has one
    {frame: rope} (or None) per rope, as in `playback`; the settle after a re-seed pauses every
    world of the batch, so batch together only ropes re-grounded at the same frames. `reuse`:
    take a warm sim of the same ropes and options (reset, bit-identical to a new one) and keep
    it after. `on_frames(parts)`, one PlaybackResult per rope of frames 0..t, is called for
    frame 0 and then every `frames_every` frames before the last (so a viewer can show them
    while the rest is simulated); its arrays are read-only views of frames that no longer
    change, and the returned results equal them on those frames.
    """
    from core.sim.rope import RopeSim

    starts = [validate_particles(p, f"particles0[{i}]") for i, p in enumerate(particles0)]
    if not starts:
        raise ValueError("batch_playback needs at least one rope")
    n = starts[0].shape[0]
    if any(s.shape[0] != n for s in starts):
        raise ValueError("batch_playback: every rope must have the same particle count")
    trajs = [_check_trajectory(p, f"poses[{i}]") for i, p in enumerate(poses)]
    if len(trajs) != len(starts):
        raise ValueError(f"{len(trajs)} trajectories for {len(starts)} ropes")
    plist = [params] * len(starts) if isinstance(params, RopeParams) else list(params)
    if len(plist) != len(starts):
        raise ValueError(f"{len(plist)} RopeParams for {len(starts)} ropes")
    if frames_every < 1:
        raise ValueError(f"frames_every must be >= 1, got {frames_every}")
    lengths = [len(t) for t in trajs]
    t_max = max(lengths)
    padded = np.stack([np.concatenate([t, np.repeat(t[-1:], t_max - len(t), 0)]) for t in trajs])

    seeds = _check_reground(reground, len(starts), lengths)
    if reuse:
        sim, key = _take_sim(starts, plist, device, sim_options)
    else:
        sim, key = RopeSim(np.stack(starts), plist, device=device, **sim_options), None
    w = len(starts)
    out_p = np.empty((t_max, w, n, 3), dtype=np.float32)
    out_g = np.empty((t_max, w, 2, 7), dtype=np.float32)
    out_o = np.empty((t_max, w, 2), dtype=np.float32)
    out_k = np.empty((t_max, w, 2), dtype=bool)

    def so_far(t: int) -> list[PlaybackResult]:
        views = [a[: t + 1] for a in (out_p, out_g, out_o, out_k)]
        for v in views:
            v.flags.writeable = False
        return [PlaybackResult(*(v[: min(t + 1, lengths[k]), k] for v in views)) for k in range(w)]

    centres = np.stack([s.mean(axis=0) for s in starts])[:, None]

    def record(t: int) -> None:
        out_p[t] = sim.particles_all()
        with np.errstate(invalid="ignore"):
            far = np.linalg.norm(out_p[t] - centres, axis=-1).max(axis=1) > FLEW_AWAY_M
        lost = far | ~np.isfinite(out_p[t]).all(axis=(1, 2))
        if lost.any():
            bad = np.flatnonzero(lost).tolist()
            why = (
                ": the starting rope did not settle on the table (look at its shape, e.g. in "
                "the corrected revision)"
                if t == 0
                else ""
            )
            raise SimulationDiverged(t, bad, why)
        cmd = sim.gripper_commands()
        out_g[t] = np.concatenate([cmd[..., :3], cmd[..., 3:7]], axis=-1)
        out_o[t] = cmd[..., 7]
        out_k[t] = sim.grasped_all()

    # grippers start at frame 0 but open, the rope settles, then frame 0's grasp commands apply
    first = padded[:, 0].copy()
    first_open = first.copy()
    first_open[:, 7] = np.maximum(first_open[:, 7], 1.0)
    first_open[:, 15] = np.maximum(first_open[:, 15], 1.0)
    sim.set_grippers(first_open)
    if settle_seconds > 0:
        sim.settle(settle_seconds)
    sim.set_grippers(first)
    record(0)
    if on_frames is not None and t_max > 1:
        on_frames(so_far(0))
    for t in range(1, t_max):
        sim.step(padded[:, t])
        if t in seeds:
            sim.reground(seeds[t])
            sim.settle(reground_settle)
        record(t)
        if on_frames is not None and t % frames_every == 0 and t < t_max - 1:
            on_frames(so_far(t))
        if progress is not None:
            progress(t, t_max)
    if key is not None:  # a run that raised is not kept (its state may be non-finite)
        _give_back(key, sim)
    return [
        PlaybackResult(
            particles=out_p[: lengths[k], k].copy(),
            gripper_poses=out_g[: lengths[k], k].copy(),
            openness=out_o[: lengths[k], k].copy(),
            grasped=out_k[: lengths[k], k].copy(),
        )
        for k in range(w)
    ]
