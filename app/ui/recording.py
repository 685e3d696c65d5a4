"""Rerun recordings of a demo (`ropetwin record`, the inspector's Record button).

Logged on a 30 Hz `frame` timeline: the fused point cloud and skeleton (static), the simulated
rope and both grippers, the human's next-k chunk (k: the recorded runs' chunk length, else the
default) and any predicted chunks, in the colours of the inspector's scene. Each entity's
frames go in one `send_columns` call (the archetypes' `.columns(...)`), not a log call per
frame: a 1,800-frame demo records in a fraction of the time (docs/benchmarks.md).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from app.ui import style
from core.data.conventions import DEFAULT_CHUNK_SIZE, FPS, actions_from_poses
from core.perception.derived import read_perception
from core.sim.derived import read_playback


def record_demo(
    demo: Any,
    out: str | Path,
    series: dict[str, Any] | None = None,
    progress: Any = None,
) -> Path:
    """Write `out` (.rrd); `series` maps variant -> ChunkSeries for predicted chunks."""
    import rerun as rr

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    rec = rr.RecordingStream(application_id="ropetwin", recording_id=f"ropetwin-{demo.id}")
    rec.save(str(tmp))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    params = demo.rope_params()
    rope_rgb = [int(255 * c) for c in params.colour]
    res = read_perception(demo)
    if res is not None:
        cols = np.asarray(res.cloud.colours, dtype=np.float64)
        rec.log(
            "world/cloud",
            rr.Points3D(
                np.asarray(res.cloud.points, np.float32),
                colors=(np.clip(cols, 0, 1) * 255).astype(np.uint8) if len(cols) else None,
                radii=0.0015,
            ),
            static=True,
        )
    latest = demo.revisions().latest()
    nodes = latest.skeleton if latest is not None else (res.skeleton.nodes if res else None)
    if nodes is not None:
        rec.log("world/skeleton", rr.LineStrips3D([np.asarray(nodes, np.float32)]), static=True)
        rec.log("world/skeleton/nodes", rr.Points3D(np.asarray(nodes), radii=0.003), static=True)
    poses = demo.poses()
    shown = [s for s in (series or {}).values() if s is not None]
    k = shown[0].chunk_size if shown else DEFAULT_CHUNK_SIZE
    pb = read_playback(demo)
    n = len(poses) if pb is None else min(len(poses), len(pb.particles))
    frames = np.arange(n)

    def send(entity: str, keep: np.ndarray, columns: Any) -> None:
        """One call for every frame of an entity (`keep`: the frames it has a value at)."""
        rec.send_columns(
            entity,
            indexes=[
                rr.TimeColumn("frame", sequence=frames[keep]),
                rr.TimeColumn("time", duration=frames[keep] / FPS),
            ],
            columns=columns,
        )

    every = np.ones(n, bool)
    if pb is not None:
        rope = np.asarray(pb.particles[:n], np.float32)
        send(
            "world/rope",
            every,
            rr.LineStrips3D.columns(strips=rope, colors=[rope_rgb] * n, radii=[params.radius] * n),
        )
        for i, arm in enumerate(("left", "right")):
            g = np.asarray(pb.gripper_poses[:n, i], np.float64)
            send(
                f"world/gripper/{arm}",
                every,
                rr.Transform3D.columns(translation=g[:, :3], quaternion=g[:, 3:7]),
            )
            openness = np.asarray(pb.openness[:n, i], np.float64)
            send(f"world/gripper/{arm}/openness", every, rr.Scalars.columns(scalars=openness))
    actions = actions_from_poses(poses)  # human_chunk(poses, t, k) for every t at once
    human = actions[np.minimum(frames[:, None] + np.arange(k)[None], len(actions) - 1)]
    chunks = {"human": (every, human)}
    for variant, s in (series or {}).items():
        got = [None if s is None else s.chunk_at(t) for t in range(n)]
        keep = np.array([c is not None for c in got], bool)
        if keep.any():
            chunks[variant] = (keep, np.stack([c for c in got if c is not None]))
    for name, (keep, c) in chunks.items():
        arms = np.stack([c[:, :, 0:3], c[:, :, 8:11]], axis=1).reshape(-1, c.shape[1], 3)
        m = len(c)
        columns = rr.LineStrips3D.columns(
            strips=arms.astype(np.float32),
            colors=[style.CHUNK_COLOURS[name]] * (2 * m),
            radii=[0.002] * (2 * m),
        ).partition([2] * m)
        send(f"world/chunks/{name}", keep, columns)
    if progress is not None:
        progress(1.0, f"{n} frames")
    rec.flush()
    rec.disconnect()
    tmp.replace(out)
    return out
