"""Two-finger parallel gripper (roughly a Robotiq 2F-140): frame convention, grasp rule, mesh.

Gripper frame (the pose `[x, y, z, qx, qy, qz, qw]` of each arm): the origin is the tool centre
point midway between the fingertip pads, +z is the approach direction (palm -> fingertips), the
fingers open and close along +-x. A top-down grasp therefore has quaternion (1, 0, 0, 0).
Openness 1 = fully open (140 mm between the pads), 0 = closed.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import numpy as np

GRIPPER_MAX_OPENING = 0.140  # [m] pad-to-pad stroke of the 2F-140
GRASP_CLOSE_BELOW = 0.5  # openness under which a gripper counts as closed (grasps)
GRASP_OPEN_ABOVE = 0.5  # openness over which a closed gripper releases
DEFAULT_CAPTURE_RADIUS = 0.02  # [m] TCP to segment centreline distance that still grasps
# A closed grip holds until the rope between the two grippers would stretch by more than this
# (fraction of the free span's rest length, plus SLIP_TOLERANCE radii); beyond, the rope slides
# through the fingers instead of the rigid holds tearing the inextensible chain apart. The rod
# kernel keeps the chain inextensible, so any allowance here is slack left in a taut rope.
SLIP_STRETCH = 0.0
SLIP_TOLERANCE = 0.0

# Mesh dimensions [m]
_PAD_LENGTH = 0.04  # along z (fingertip pad)
_FINGER_LENGTH = 0.09  # finger from knuckle to tip, along z
_FINGER_THICK = 0.012  # along x
_FINGER_WIDTH = 0.027  # along y
_PALM = (0.17, 0.06, 0.075)  # x, y, z of the body box behind the fingers


@dataclass
class GripperState:
    """Per-frame state of both grippers: poses (2, 7) xyz+xyzw, openness (2,), grasped (2,)."""

    poses: np.ndarray
    openness: np.ndarray
    grasped: np.ndarray


def is_closed(openness, was_closed):
    """Closed/open decision with the thresholds above (hysteresis if they differ).

    Scalars give a bool; arrays (e.g. every world's grips at once) give a bool array."""
    o = np.asarray(openness)
    out = np.where(was_closed, ~(o > GRASP_OPEN_ABOVE), o < GRASP_CLOSE_BELOW)
    return bool(out) if out.ndim == 0 else out


def pick_segments(
    tcp: np.ndarray,
    seg_a: np.ndarray,
    seg_b: np.ndarray,
    capture_radius: float,
    max_segments: int = 2,
    taken: Collection[int] = (),
) -> list[int]:
    """Indices of the segments (a->b endpoints, (S,3) each) within capture_radius of the TCP.

    Nearest first, at most `max_segments`, only a contiguous run around the nearest one so a
    gripper never grabs two strands of a knot at once. Segments in `taken` (held by the other
    gripper) are never picked: two rigid holds on one segment fight each other without bound.
    """
    d = segment_point_distance(seg_a, seg_b, tcp)
    if len(taken):
        d[np.asarray(list(taken), dtype=int)] = np.inf
    nearest = int(np.argmin(d))
    if d[nearest] > capture_radius:
        return []
    picked = [nearest]
    for cand in sorted(
        (i for i in (nearest - 1, nearest + 1) if 0 <= i < len(d)), key=lambda i: d[i]
    ):
        if len(picked) >= max_segments:
            break
        if d[cand] <= capture_radius:
            picked.append(cand)
    return picked


def segment_point_distance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Distance from point p to each segment a[i]-b[i]."""
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=1) / np.maximum(np.sum(ab * ab, axis=1), 1e-18), 0, 1)
    closest = a + t[:, None] * ab
    return np.linalg.norm(closest - p, axis=1)


def finger_offsets(openness: float) -> float:
    """x position of each pad's inner face for an openness in [0, 1] (half the opening)."""
    return 0.5 * GRIPPER_MAX_OPENING * float(np.clip(openness, 0.0, 1.0))


def gripper_boxes(openness: float = 1.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """The gripper's boxes (palm, two fingers) in its own frame: (centre, extents) each [m]."""
    half = finger_offsets(openness)
    boxes = [
        (np.array([0.0, 0.0, -_FINGER_LENGTH - _PALM[2] / 2 + _PAD_LENGTH / 2]), np.array(_PALM))
    ]
    for sign in (-1.0, 1.0):
        x = sign * (half + _FINGER_THICK / 2)
        boxes.append(
            (
                np.array([x, 0.0, -_FINGER_LENGTH / 2 + _PAD_LENGTH / 2]),
                np.array([_FINGER_THICK, _FINGER_WIDTH, _FINGER_LENGTH]),
            )
        )
    return boxes


def gripper_mesh(openness: float = 1.0):
    """Trimesh of the gripper in its own frame (TCP at the origin, +z approach) for drawing."""
    import trimesh

    parts = []
    for centre, extents in gripper_boxes(openness):
        box = trimesh.creation.box(extents=extents)
        box.apply_translation(centre)
        parts.append(box)
    mesh = trimesh.util.concatenate(parts)
    mesh.visual.face_colors = (60, 60, 70, 255)
    return mesh
