"""Read a Rerun recording back with rerun's own reader (`rerun.chunk.RrdReader`), so tests
check what a viewer would load instead of searching the file's bytes."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def read_rrd(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Every row logged per entity path ("/world/rope", ...), each row a dict of its columns
    (timelines such as "frame", and components such as "LineStrips3D:strips")."""
    import rerun as rr

    rows: dict[str, list[dict[str, Any]]] = {}
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        rows.setdefault(chunk.entity_path, []).extend(chunk.to_record_batch().to_pylist())
    return rows


def by_frame(rows: list[dict[str, Any]], column: str, timeline: str = "frame") -> list[Any]:
    """The values of one component, ordered by a sequence timeline (rows without it skipped)."""
    timed = [r for r in rows if r.get(timeline) is not None and r.get(column) is not None]
    return [r[column] for r in sorted(timed, key=lambda r: r[timeline])]


def assert_demo_recording(path: str | Path, demo: Any) -> None:
    """A `ropetwin record` / "Record to Rerun" file of a core.data Demo holds, frame by frame,
    the demo's playback rope and grippers and the human's next-20 chunk of both arms, and the
    perception cloud once (static)."""
    import numpy as np

    from core.perception.derived import read_perception
    from core.sim.derived import read_playback

    rec = read_rrd(path)
    pb, poses = read_playback(demo), demo.poses()
    n = len(pb.particles)
    rope = np.array([s[0] for s in by_frame(rec["/world/rope"], "LineStrips3D:strips")])
    np.testing.assert_allclose(rope, pb.particles, atol=1e-6)
    for i, arm in enumerate(("left", "right")):
        got = by_frame(rec[f"/world/gripper/{arm}"], "Transform3D:translation")
        np.testing.assert_allclose(np.array(got)[:, 0], pb.gripper_poses[:, i, :3], atol=1e-6)
    human = by_frame(rec["/world/chunks/human"], "LineStrips3D:strips")
    assert len(human) == n
    for t in (0, n // 2, n - 1):
        want = poses[np.minimum(np.arange(t + 1, t + 21), len(poses) - 1)]
        np.testing.assert_allclose(np.array(human[t][0]), want[:, 0:3], atol=1e-6)
        np.testing.assert_allclose(np.array(human[t][1]), want[:, 8:11], atol=1e-6)
    (cloud,) = [r["Points3D:positions"] for r in rec["/world/cloud"] if r.get("Points3D:positions")]
    np.testing.assert_allclose(np.array(cloud), read_perception(demo).cloud.points, atol=1e-6)
