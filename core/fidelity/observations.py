"""What one demo holds to check the twin against, loaded once and reused for any playback.

- wrist: per calibrated wrist camera, the rope's pixels in every frame, segmented without
  weights (a colour model learnt from the demo's own snapshot: the perceived rope's pixels
  vs the rest of the image);
- later snapshots: the rope perceived in each snapshots/<frame>/ (cached in
  derived/snapshots/<frame>/perception.json, redone when the snapshot changes);
- truth (synthetic demos only): the world rope's trajectory, ground_truth/world_particles.npy.

`load_observations(demo)` does the expensive part (decoding, segmenting, perceiving) once;
`core.fidelity.drift.measure_drift(obs, playback)` is then cheap for each candidate playback.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.fidelity.wrist import ColourModel, PinholeView, learn_colour_model, segment_rope


@dataclass
class WristObservation:
    """One calibrated wrist camera and the rope pixels it saw in each frame."""

    camera: Any  # core.data.wrist_cameras.WristCamera
    masks: np.ndarray  # (T, H, W) bool

    def view(self, gripper_poses: np.ndarray, frame: int) -> PinholeView:
        """The camera at `frame`, its gripper at gripper_poses[frame] (T, 2, 7)."""
        cam = self.camera
        T = cam.T_world_cam(np.asarray(gripper_poses[frame, cam.arm_index], dtype=np.float64))
        return PinholeView(cam.K, T, cam.width, cam.height)


@dataclass
class SnapshotObservation:
    """The rope perceived in a later snapshot: particles (N, 3) and its crossings."""

    frame: int
    particles: np.ndarray
    crossings: list[tuple[float, float]]  # (s_over, s_under) as perceived
    warnings: list[str] = field(default_factory=list)


@dataclass
class Observations:
    """Everything a demo offers to check its twin against (any part may be empty)."""

    demo_id: str
    radius: float
    n_frames: int
    wrist: list[WristObservation] = field(default_factory=list)
    snapshots: list[SnapshotObservation] = field(default_factory=list)
    truth: np.ndarray | None = None  # (T, Nw, 3) world rope, synthetic demos
    colour_model: ColourModel | None = None
    problems: list[str] = field(default_factory=list)  # what could not be observed, and why

    @property
    def empty(self) -> bool:
        return not self.wrist and not self.snapshots and self.truth is None


# ------------------------------------------------------------------------------ wrist


def snapshot_colour_model(
    snapshot: Any, particles: np.ndarray, radius: float, cloud: Any = None
) -> ColourModel:
    """Learn the rope's colour from a snapshot. With perception's rope `cloud` (points and
    colours of the pixels its segmenter kept), the cloud's colours are the rope and pixels far
    from its points the background, whatever the particle fit; without one, the rope
    `particles` (N, 3) projected into each view mark the rope's pixels."""
    import cv2

    from core.fidelity.wrist import point_mask, project_rope

    use_cloud = cloud is not None and len(cloud.points) >= 50
    images, masks = [], []
    for cam in snapshot.cameras:
        view = PinholeView.of(cam)
        if use_cloud:
            near = point_mask(view, cloud.points).astype(np.uint8)
            mask = cv2.dilate(near, np.ones((5, 5), np.uint8)).astype(bool)
        else:
            mask, _ = project_rope(view, particles, radius)
        images.append(snapshot.rgb(cam.name))
        masks.append(mask)
    return learn_colour_model(images, masks, cloud.colours if use_cloud else None)


def segment_stream(frames: np.ndarray, model: ColourModel) -> np.ndarray:
    """(T, H, W) bool rope masks of an RGB stream (T, H, W, 3)."""
    return np.stack([segment_rope(f, model) for f in frames])


def load_wrist(demo: Any, model: ColourModel) -> list[WristObservation]:
    """Every calibrated wrist camera of the demo with its segmented frames."""
    from core.data.errors import DemoFormatError
    from core.data.wrist_cameras import demo_wrist_cameras

    cameras = demo_wrist_cameras(demo.path) or []
    out = []
    for cam in cameras:
        frames = demo.wrist_frames(cam.name)
        if frames.shape[1:3] != (cam.height, cam.width):
            raise DemoFormatError(
                demo.wrist_path(cam.name),
                f"frames are {frames.shape[2]}x{frames.shape[1]} but wrist/cameras.json says "
                f"{cam.width}x{cam.height}",
            )
        out.append(WristObservation(cam, segment_stream(frames, model)))
    return out


def perception_cloud(demo: Any) -> Any:
    """The rope cloud of the demo's derived perception (None before perception)."""
    from core.perception.derived import read_perception

    try:
        res = read_perception(demo)
    except ValueError:  # a broken perception.json: fall back to the particles
        return None
    return None if res is None else res.cloud


# --------------------------------------------------------------------- later snapshots


def _snapshot_key(folder: Path) -> list[int]:
    """Size and mtime of every file of a snapshot folder: a changed snapshot is perceived again."""
    files = sorted(p for p in folder.rglob("*") if p.is_file())
    return [v for p in files for v in (p.stat().st_size, p.stat().st_mtime_ns)]


def perceive_later_snapshot(demo: Any, frame: int, segmenter: str = "auto") -> Any:
    """The PerceptionResult of snapshots/<frame>/, cached in derived/snapshots/<frame>/."""
    import json

    from core.data.atomic import atomic_write_json
    from core.data.later_snapshots import later_snapshot_dir
    from core.perception import PerceptionError, PerceptionResult, perceive

    src = later_snapshot_dir(demo.path, frame)
    out = demo.derived_dir / "snapshots" / str(frame)
    key = {"snapshot": _snapshot_key(src), "segmenter": segmenter}
    try:
        if json.loads((out / "key.json").read_text()) == key:
            return PerceptionResult.from_json(out / "perception.json")
    except (OSError, ValueError, PerceptionError):  # missing, stale or unreadable: redo it
        pass
    res = perceive(src, segmenter=segmenter)
    res.to_json(out / "perception.json", include_cloud=False)
    atomic_write_json(out / "key.json", key)
    return res


def load_snapshots(demo: Any, segmenter: str = "auto") -> tuple[list[SnapshotObservation], list]:
    """The perceived rope of every later snapshot; snapshots perception rejects are listed as
    problems instead (the other measures still run)."""
    from core.data.later_snapshots import later_snapshot_frames
    from core.perception import PerceptionError

    out, problems = [], []
    for frame in later_snapshot_frames(demo.path):
        try:
            res = perceive_later_snapshot(demo, frame, segmenter)
        except PerceptionError as exc:
            problems.append(f"later snapshot at frame {frame}: {exc}")
            continue
        cross = [(float(c.s_over), float(c.s_under)) for c in res.crossings]
        out.append(SnapshotObservation(frame, res.particles, cross, list(res.diagnostics.warnings)))
    return out, problems


# ------------------------------------------------------------------------------- demo


def load_observations(
    demo: Any, particles0: np.ndarray | None = None, segmenter: str = "auto"
) -> Observations:
    """Load (and segment / perceive) everything demo `demo` observed during its run.

    The wrist segmenter learns the rope's colour from the pre-grasp snapshot: from perception's
    rope cloud when there is one, else from `particles0` (default: the demo's current initial
    state) projected into it.
    """
    from core.data.wrist_cameras import demo_wrist_cameras
    from core.perception.derived import initial_particles

    radius = float(demo.rope_params().radius)
    obs = Observations(demo.id, radius, int(demo.poses().shape[0]))
    obs.snapshots, obs.problems = load_snapshots(demo, segmenter)
    if demo_wrist_cameras(demo.path):
        try:
            start = initial_particles(demo) if particles0 is None else particles0
            obs.colour_model = snapshot_colour_model(
                demo.snapshot(), start, radius, perception_cloud(demo)
            )
        except ValueError as exc:  # incl. DemoFormatError: no snapshot or no perception yet
            obs.problems.append(f"wrist cameras: cannot learn the rope's colour ({exc})")
        else:
            obs.wrist = load_wrist(demo, obs.colour_model)
    truth = demo.ground_truth("world_particles")
    if truth is not None:
        obs.truth = np.asarray(truth, dtype=np.float64)
    return obs
