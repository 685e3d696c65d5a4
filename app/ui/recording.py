"""Rerun recordings of a demo (`ropetwin record`, the inspector's Record button).

Logged on a 30 Hz `frame` timeline: the fused point cloud and skeleton (static), the simulated
rope and both grippers, the human's next-k chunk (k: the recorded runs' chunk length, else the
default) and any predicted chunks, in the colours of the inspector's scene.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from app.server.compare import human_chunk
from app.ui import style
from core.data.conventions import DEFAULT_CHUNK_SIZE, FPS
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
    for t in range(n):
        rec.set_time("frame", sequence=t)
        rec.set_time("time", duration=t / FPS)
        if pb is not None:
            rec.log(
                "world/rope",
                rr.LineStrips3D([pb.particles[t]], colors=[rope_rgb], radii=params.radius),
            )
            for i, arm in enumerate(("left", "right")):
                g = pb.gripper_poses[t, i]
                rec.log(
                    f"world/gripper/{arm}",
                    rr.Transform3D(translation=g[:3], quaternion=rr.Quaternion(xyzw=g[3:7])),
                )
                rec.log(f"world/gripper/{arm}/openness", rr.Scalars(float(pb.openness[t, i])))
        chunks = {"human": human_chunk(poses, t, k)}
        for variant, s in (series or {}).items():
            c = None if s is None else s.chunk_at(t)
            if c is not None:
                chunks[variant] = c
        for name, c in chunks.items():
            rec.log(
                f"world/chunks/{name}",
                rr.LineStrips3D(
                    [c[:, 0:3], c[:, 8:11]], colors=[style.CHUNK_COLOURS[name]] * 2, radii=0.002
                ),
            )
        if progress is not None and t % 10 == 0:
            progress((t + 1) / n, f"frame {t + 1}/{n}")
    rec.flush()
    rec.disconnect()
    tmp.replace(out)
    return out
