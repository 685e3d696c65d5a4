"""One exported episode: what a demo contributes to an export (teleop, the latest revision's
playback particles, wrist video paths, its manifest entry), and which demos are exported."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.data.conventions import actions_from_poses
from core.data.demo import Demo
from core.data.store import Dataset
from core.perception.derived import initial_particles
from core.sim.derived import read_playback_particles

SPLIT_ORDER = ("train", "val", "test")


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
