"""Wrist cameras: one RGB-D camera fixed to each gripper, rendered along a rope trajectory.

The camera sits on the gripper body behind the fingers, offset sideways, looking along the
approach axis towards the fingertips (like a RealSense on a Robotiq wrist), so the fingers
and the rope between them are in view, as in ALOHA-style wrist streams.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache

import numpy as np

from core.synth.render import (
    GRIPPER_COLOUR,
    Camera,
    SceneMesh,
    intrinsics,
    pose_to_matrix,
    render_views,
    rope_scene_mesh,
    table_mesh,
)

WRIST_CAMS = ("left", "right")
# camera mount in the gripper frame (TCP origin, +z approach, fingers along x); the y offset is
# mirrored per arm so each camera sits on its arm's outer side (world +y for the left arm
# with the gripper's usual yaw, whose local +y points to world -y)
MOUNT_EYE = np.array([0.0, 0.065, -0.11])
MOUNT_TARGET = np.array([0.0, 0.0, 0.12])
MOUNT_SIDE = {"left": -1.0, "right": 1.0}


def mount_transform(side: float = 1.0) -> np.ndarray:
    """T_gripper_cam (4x4): OpenCV camera axes in the gripper frame; `side` mirrors y."""
    eye = MOUNT_EYE * np.array([1.0, side, 1.0])
    z = MOUNT_TARGET - eye
    z /= np.linalg.norm(z)
    x = np.array([side, 0.0, 0.0])  # keep a right-handed frame when mirrored
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def wrist_cameras(
    gripper_poses: np.ndarray, width: int = 224, height: int = 224, hfov_deg: float = 80.0
) -> list[Camera]:
    """The two wrist cameras ("left", "right") for gripper poses (2,7) `[x,y,z,qx,qy,qz,qw]`."""
    K = intrinsics(width, height, hfov_deg)
    poses = np.asarray(gripper_poses, dtype=np.float64).reshape(2, 7)
    return [
        Camera(name, width, height, K.copy(), pose_to_matrix(p) @ mount_transform(MOUNT_SIDE[name]))
        for name, p in zip(WRIST_CAMS, poses, strict=True)
    ]


def wrist_calibration(width: int = 224, height: int = 224, hfov_deg: float = 80.0):
    """The two wrist cameras' calibration (core.data WristCamera: K and T_gripper_cam), what
    `wrist_cameras` places at each gripper pose; stored as wrist/cameras.json."""
    from core.data.wrist_cameras import WristCamera

    K = intrinsics(width, height, hfov_deg)
    return [
        WristCamera(name, name, width, height, K.copy(), mount_transform(MOUNT_SIDE[name]))
        for name in WRIST_CAMS
    ]


@cache
def _gripper_geometry(openness_step: int) -> tuple[np.ndarray, np.ndarray]:
    """Gripper mesh (vertices, faces) in its own frame at openness step/20 (cached)."""
    from core.sim.gripper import gripper_mesh

    mesh = gripper_mesh(openness_step / 20.0)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces)


def gripper_meshes(gripper_poses: np.ndarray, openness: Sequence[float]) -> list[SceneMesh]:
    """World-space SceneMeshes of both grippers (core.sim's gripper geometry)."""
    out = []
    for pose, opn in zip(np.asarray(gripper_poses).reshape(2, 7), openness, strict=True):
        v, f = _gripper_geometry(int(round(float(np.clip(opn, 0.0, 1.0)) * 20)))
        T = pose_to_matrix(pose)
        out.append(SceneMesh(v @ T[:3, :3].T + T[:3, 3], f, GRIPPER_COLOUR, label="gripper"))
    return out


def render_wrist_streams(
    particles: np.ndarray,
    gripper_poses: np.ndarray,
    openness: np.ndarray,
    radius: float,
    colour: Sequence[float],
    rng: np.random.Generator,
    width: int = 224,
    height: int = 224,
    table: SceneMesh | None = None,
    progress=None,
    depth_out: dict[str, np.ndarray] | None = None,
    depth_rng: np.random.Generator | None = None,
) -> dict[str, np.ndarray]:
    """RGB streams {cam: (T,H,W,3) uint8} of both wrist cameras along a rope trajectory.

    particles (T,N,3), gripper_poses (T,2,7), openness (T,2): a core.sim PlaybackResult's.
    With `depth_out` (a dict to fill), the same cameras' depth is rendered too, with the
    depth-sensor model (render_views): {cam: (T,H,W) float32 metres, 0 = no measurement}; its
    noise comes from `depth_rng`, so the RGB streams are the same with or without depth.
    """
    T = len(particles)
    if gripper_poses.shape[:2] != (T, 2) or openness.shape != (T, 2):
        raise ValueError(
            f"render_wrist_streams: {T} rope frames but gripper poses {gripper_poses.shape} "
            f"and openness {openness.shape}"
        )
    table = table if table is not None else table_mesh()
    out = {cam: np.empty((T, height, width, 3), dtype=np.uint8) for cam in WRIST_CAMS}
    with_depth = depth_out is not None
    if with_depth:
        depth_rng = depth_rng if depth_rng is not None else np.random.default_rng(0)
        for cam in WRIST_CAMS:
            depth_out[cam] = np.empty((T, height, width), dtype=np.float32)
    for t in range(T):
        scene = [
            table,
            rope_scene_mesh(particles[t], radius, colour, sides=8),
            *gripper_meshes(gripper_poses[t], openness[t]),
        ]
        views = render_views(
            scene,
            wrist_cameras(gripper_poses[t], width, height),
            rng,
            noise=True,
            rgb_only=not with_depth,
            depth_rng=depth_rng,
        )
        for cam in WRIST_CAMS:
            out[cam][t] = views[cam][0]
            if with_depth:
                depth_out[cam][t] = views[cam][1]
        if progress is not None:
            progress(t + 1, T)
    return out
