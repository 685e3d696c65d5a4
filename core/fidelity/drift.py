"""Drift of the twin, per demo: its playback against everything the demo observed.

- at each later snapshot: the perceived rope vs the twin's particles at that frame (mean and
  max point distance, the direction that matches best) and whether the crossings' over/under
  sequence agrees;
- at every frame: each calibrated wrist camera's rope pixels vs the twin's rope (and its
  grippers, which hide rope) projected into it: IoU and symmetric chamfer distance [px];
- synthetic demos: the twin vs the world rope (ground truth) at every frame.

`measure_drift(obs, ...)` is pure and cheap given `Observations` (system identification calls
it per candidate); `drift_demo(demo)` measures the demo's derived playback and writes
derived/drift.json (metres, pixels; `null` where a frame has nothing to compare).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from core.fidelity.observations import Observations, WristObservation
from core.fidelity.rope_distance import (
    crossing_fractions,
    overunder_sequence,
    resample_trajectory,
    rope_distance,
    sequences_agree,
)
from core.fidelity.wrist import chamfer_px, mask_iou, project_rope

DRIFT_FILE = "drift.json"
FORMAT = "ropetwin-drift"
VERSION = 1


def _mean(values: list[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.mean(v)) if v else None


def truth_drift(truth: np.ndarray, particles: np.ndarray) -> dict[str, Any]:
    """Twin (T, N, 3) vs world rope (T', Nw, 3) per frame, the world resampled to N points;
    the direction is chosen once, at frame 0 (a perceived start may run the other way)."""
    n = min(len(truth), len(particles))
    world = resample_trajectory(truth[:n], particles.shape[1])
    twin = np.asarray(particles[:n], dtype=np.float64)
    flip = rope_distance(world[0], twin[0]).reversed
    if flip:
        twin = twin[:, ::-1]
    d = np.linalg.norm(twin - world, axis=-1)
    return {"mean_m": d.mean(axis=1).tolist(), "max_m": d.max(axis=1).tolist(), "reversed": flip}


def snapshot_drift(obs: Observations, particles: np.ndarray) -> list[dict[str, Any]]:
    """Each later snapshot's perceived rope vs the twin at its frame (+ the truth there)."""
    out = []
    for snap in obs.snapshots:
        if snap.frame >= len(particles):
            continue
        twin = np.asarray(particles[snap.frame], dtype=np.float64)
        dist = rope_distance(snap.particles, twin)
        seen_seq = overunder_sequence(snap.crossings)
        twin_seq = overunder_sequence(crossing_fractions(twin))
        row = {
            "frame": snap.frame,
            **dist.to_dict(),
            "overunder_seen": seen_seq,
            "overunder_twin": twin_seq[::-1] if dist.reversed else twin_seq,
            "overunder_agree": sequences_agree(seen_seq, twin_seq, dist.reversed),
            "warnings": snap.warnings,
        }
        if obs.truth is not None and snap.frame < len(obs.truth):
            row["truth_mean_m"] = rope_distance(obs.truth[snap.frame], twin).mean
            row["perceived_vs_truth_mean_m"] = rope_distance(
                obs.truth[snap.frame], snap.particles
            ).mean
        out.append(row)
    return out


def wrist_frame_masks(
    cam: WristObservation,
    frame: int,
    particles: np.ndarray,
    gripper_poses: np.ndarray,
    openness: np.ndarray,
    radius: float,
    gripper_mask: bool = False,
) -> tuple[np.ndarray, np.ndarray | None]:
    """The twin's rope (and optionally grippers) projected into camera `cam` at `frame`."""
    view = cam.view(gripper_poses, frame)
    return project_rope(
        view, particles[frame], radius, gripper_poses[frame], openness[frame], gripper_mask
    )


def wrist_drift(
    obs: Observations,
    particles: np.ndarray,
    gripper_poses: np.ndarray,
    openness: np.ndarray,
    frame_step: int = 1,
) -> dict[str, Any]:
    """Per-frame IoU and chamfer [px] of each wrist camera, and their mean over cameras."""
    n = min(len(particles), obs.n_frames, *(len(c.masks) for c in obs.wrist))
    frames = list(range(0, n, max(1, int(frame_step))))
    cams: dict[str, dict[str, list]] = {}
    for cam in obs.wrist:
        ious, chamfers = [], []
        for f in frames:
            twin, _ = wrist_frame_masks(cam, f, particles, gripper_poses, openness, obs.radius)
            ious.append(mask_iou(twin, cam.masks[f]))
            chamfers.append(chamfer_px(twin, cam.masks[f]))
        cams[cam.camera.name] = {"iou": ious, "chamfer_px": chamfers}
    per_frame = list(zip(*(c["iou"] for c in cams.values()), strict=True))
    per_frame_c = list(zip(*(c["chamfer_px"] for c in cams.values()), strict=True))
    return {
        "frames": frames,
        "cameras": cams,
        "iou": [_mean(list(v)) for v in per_frame],
        "chamfer_px": [_mean(list(v)) for v in per_frame_c],
    }


def measure_drift(
    obs: Observations,
    particles: np.ndarray,
    gripper_poses: np.ndarray,
    openness: np.ndarray,
    frame_step: int = 1,
) -> dict[str, Any]:
    """All drift measures of one twin trajectory (T, N, 3) with its grippers (T, 2, 7), (T, 2)
    against a demo's observations; `frame_step` > 1 compares every k-th wrist frame only."""
    out: dict[str, Any] = {"format": FORMAT, "version": VERSION, "demo_id": obs.demo_id}
    out["snapshots"] = snapshot_drift(obs, particles)
    out["wrist"] = (
        wrist_drift(obs, particles, gripper_poses, openness, frame_step) if obs.wrist else None
    )
    out["truth"] = truth_drift(obs.truth, particles) if obs.truth is not None else None
    out["problems"] = list(obs.problems)
    out["summary"] = summarize(out)
    return out


def summarize(d: dict[str, Any]) -> dict[str, Any]:
    """One line of numbers per demo: what the demo list sorts by and `ropetwin drift` prints."""
    s: dict[str, Any] = {}
    snaps = d.get("snapshots") or []
    s["snapshots"] = len(snaps)
    s["snapshot_mean_m"] = _mean([r["mean_m"] for r in snaps])
    s["snapshot_max_m"] = max((r["max_m"] for r in snaps), default=None)
    s["overunder_agree"] = sum(bool(r["overunder_agree"]) for r in snaps)
    w = d.get("wrist")
    s["wrist_iou"] = _mean(w["iou"]) if w else None
    s["wrist_chamfer_px"] = _mean(w["chamfer_px"]) if w else None
    t = d.get("truth")
    s["truth_mean_m"] = float(np.mean(t["mean_m"])) if t else None
    s["truth_last_m"] = float(t["mean_m"][-1]) if t else None
    return s


# ----------------------------------------------------------------------------- per demo


def drift_path(demo: Any):
    return demo.derived_dir / DRIFT_FILE


def _playback_stamp(demo: Any) -> dict[str, Any]:
    stage = demo.provenance().get("playback") or {}
    return {"revision": stage.get("revision"), "time": stage.get("time")}


def drift_demo(
    demo: Any, obs: Observations | None = None, write: bool = True, frame_step: int = 1
) -> dict[str, Any]:
    """Measure the demo's derived playback against its observations (loaded when not given)
    and write derived/drift.json; raises DemoFormatError when the demo has no playback."""
    from core.data.atomic import atomic_write_json
    from core.data.errors import DemoFormatError
    from core.data.later_snapshots import later_snapshot_frames
    from core.sim.derived import read_playback

    pb = read_playback(demo)
    if pb is None:
        raise DemoFormatError(demo.derived_dir / "playback.npz", "no playback yet (run process)")
    obs = obs if obs is not None else load_observations_for(demo)
    out = measure_drift(obs, pb.particles, pb.gripper_poses, pb.openness, frame_step)
    out["playback"] = _playback_stamp(demo)
    out["later_snapshot_frames"] = later_snapshot_frames(demo.path)
    out["frame_step"] = int(frame_step)
    if write:
        atomic_write_json(drift_path(demo), out, indent=None)
        demo.record_provenance("drift", params={"frame_step": int(frame_step)})
    return out


def load_observations_for(demo: Any) -> Observations:
    """The demo's observations, perceiving later snapshots with the demo's own segmenter."""
    from core.fidelity.observations import load_observations

    seg = (demo.provenance().get("perception") or {}).get("params", {}).get("segmenter", "auto")
    return load_observations(demo, segmenter=seg)


def read_drift(demo: Any) -> dict[str, Any] | None:
    """derived/drift.json, or None before it was computed."""
    from core.data.errors import DemoFormatError

    file = drift_path(demo)
    if not file.exists():
        return None
    try:
        doc = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DemoFormatError(file, f"invalid JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise DemoFormatError(file, f"not a {FORMAT} file")
    return doc


def drift_is_current(demo: Any) -> bool:
    """Whether derived/drift.json measured the current playback and the current snapshots."""
    from core.data.errors import DemoFormatError
    from core.data.later_snapshots import later_snapshot_frames

    try:
        doc = read_drift(demo)
    except DemoFormatError:
        return False
    return (
        doc is not None
        and doc.get("playback") == _playback_stamp(demo)
        and doc.get("later_snapshot_frames") == later_snapshot_frames(demo.path)
    )


def has_observations(demo: Any) -> bool:
    """Whether the demo has anything to measure drift against (wrist calibration, later
    snapshots or world truth)."""
    from core.data.later_snapshots import later_snapshot_frames
    from core.data.wrist_cameras import CAMERAS_FILE, WRIST_DIR

    return bool(
        later_snapshot_frames(demo.path)
        or (demo.path / WRIST_DIR / CAMERAS_FILE).exists()
        or (demo.path / "ground_truth" / "world_particles.npy").exists()
    )


class WristProjector:
    """What a Drift view draws for a wrist camera at a frame: the recorded image, the twin's
    rope and grippers projected into it, and the rope pixels segmented there.

    Reads the calibration, the playback (or takes `playback`, e.g. of an unsaved revision) and
    the rope's colour model once; each stream is decoded on first use.
    """

    def __init__(self, demo: Any, playback: Any = None) -> None:
        from core.data.wrist_cameras import demo_wrist_cameras
        from core.fidelity.observations import perception_cloud, snapshot_colour_model
        from core.perception.derived import initial_particles
        from core.sim.derived import read_playback

        self.demo = demo
        self.playback = playback if playback is not None else read_playback(demo)
        if self.playback is None:
            raise ValueError(f"{demo.path}: no playback yet (run process)")
        self._cams = {c.name: c for c in demo_wrist_cameras(demo.path) or []}
        self.radius = float(demo.rope_params().radius)
        self.model = None
        if self._cams:
            start, cloud = initial_particles(demo), perception_cloud(demo)
            self.model = snapshot_colour_model(demo.snapshot(), start, self.radius, cloud)
        self._frames: dict[str, np.ndarray] = {}

    @property
    def cameras(self) -> list[str]:
        return list(self._cams)

    def frame(self, camera: str, frame: int) -> dict[str, np.ndarray]:
        """{"rgb" (H,W,3) uint8, "twin_rope", "twin_gripper", "seen" (H,W) bool} at `frame`."""
        from core.fidelity.wrist import segment_rope

        if camera not in self._cams:
            raise KeyError(f"{self.demo.path}: no calibrated wrist camera {camera!r}")
        if camera not in self._frames:
            self._frames[camera] = self.demo.wrist_frames(camera)
        rgb = self._frames[camera][frame]
        pb = self.playback
        cam = WristObservation(self._cams[camera], np.zeros((0,), bool))
        rope, grip = wrist_frame_masks(
            cam, frame, pb.particles, pb.gripper_poses, pb.openness, self.radius, True
        )
        seen = segment_rope(rgb, self.model)
        return {"rgb": rgb, "twin_rope": rope, "twin_gripper": grip, "seen": seen}
