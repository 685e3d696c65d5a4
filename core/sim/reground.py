"""Re-grounding the rope twin: re-seed a world's rope from an observed rope in the middle of a
playback (e.g. the rope perceived in a later snapshot), keeping its grasps.

The observed points are ordered the way the twin's rope runs now (perception may trace it from
the other end: the grips decide, else the ends, `same_direction`), made whole from the twin where
an end was not seen (`complete_from_twin`), prepared much as a start is (rest length, above the
table, crossings pulled apart, but only a little: `reseed_points`) and put at rest; a gripper
that held the rope holds the segments of the new rope nearest its TCP. A part of RopeSim (a mixin
over its state and joint arrays).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from core.data.polyline import cumulative_arc_length, length_problem, points_at
from core.sim import quat as Q
from core.sim.geometry import resample_to_rest, segment_frames, separate_crossings
from core.sim.gripper import pick_segments, segment_point_distance
from core.sim.model import GRASP_JOINTS_PER_GRIPPER
from core.sim.validation import validate_particles

# A start's crossing separation (30 rounds) lifts a tight knot resampled to the twin's coarser
# capsules by up to 15 cm (measured on the world rope at later snapshots: 17-59 mm mean off);
# two rounds keep it within 3 mm and leave the rest to the sim's contacts.
SEPARATION_ROUNDS = 2
# the grips decide a re-seed's direction when they tell the two ways apart by this much: a grip
# at fraction s votes by how much nearer s the rope under it lies one way than the other (nothing
# from the rope's middle, up to 1 at an end)
GRIP_VOTE = 0.1
GRIP_REACH = 0.03  # [m] observed rope within this of a grip's TCP (table plane) lies under it
PLACEMENTS = 41  # offsets tried when laying a short observed rope along the twin


def reseed_points(points: np.ndarray, params, n: int) -> np.ndarray:
    """An observed rope as the twin's new state: n points at rest length, above the table,
    crossing strands pulled apart by at most SEPARATION_ROUNDS rounds."""
    pts = resample_to_rest(validate_particles(points, "observed rope"), n, params.length)
    pts[:, 2] = np.maximum(pts[:, 2], params.radius + 2e-4)
    return separate_crossings(pts, params.radius, iterations=SEPARATION_ROUNDS)


def complete_from_twin(seen: np.ndarray, current: np.ndarray, length: float) -> np.ndarray:
    """An observed rope shorter than `length` (an end hidden, e.g. under a gripper) made whole
    from the twin's `current` rope (same direction): laid along the twin where it matches it
    best, the missing ends are the twin's own, moved to join it. Centring it instead (as a start
    is) shifts every point along the rope by half the missing length."""
    seen = np.asarray(seen, np.float64)
    s_seen = cumulative_arc_length(seen)
    missing = length - s_seen[-1]
    if missing <= 0.0:
        return seen
    twin = np.asarray(current, np.float64)
    s_twin = cumulative_arc_length(twin)

    def along(s):  # the twin's points at arc lengths s of the rest length
        return points_at(twin, np.asarray(s) * (s_twin[-1] / length), s_twin)

    offsets = np.linspace(0.0, missing, PLACEMENTS)
    cost = [np.linalg.norm(along(o + s_seen) - seen, axis=1).mean() for o in offsets]
    o = float(offsets[int(np.argmin(cost))])
    step = length / max(len(twin) - 1, 1)
    head = along(np.arange(0.0, o, step))
    tail = along(np.arange(length, o + s_seen[-1], -step)[::-1])
    if len(head):
        head += seen[0] - along(o)
    if len(tail):
        tail += seen[-1] - along(o + s_seen[-1])
    return np.concatenate([head, seen, tail])


def reground_problem(points: np.ndarray, length: float, what: str = "observed rope"):
    """Why an observed rope (`what`) cannot seed the twin (None when it can): a rope perceived
    only in part (a piece dropped, an end hidden) would be stretched to the rest length."""
    return length_problem(validate_particles(points, what), length, what)


def same_direction(
    current: np.ndarray,
    new: np.ndarray,
    grips: Sequence[tuple[np.ndarray, float]] = (),
) -> np.ndarray:
    """`new` (M, 3), reversed where it runs the other way than `current` (N, 3).

    `grips`: (TCP position, fraction of the rope's length from its first point) for each place a
    gripper holds, or last let go of, the current rope. The rope the grippers handled lies
    under them in both, at the same fraction (a drifted twin's grasps still match the world's
    within a few per cent), so they decide where they tell the ways apart; else the ends do
    (not the whole length: a twin that drifted far can lie closer to the observed rope reversed
    over its middle, while its ends stay where the grippers put them).
    """
    a = np.asarray(current, np.float64)
    b = np.asarray(new, np.float64)
    vote = 0.0  # > 0: the grips say reversed
    at = np.linspace(0.0, 1.0, len(b))
    for tcp, frac in grips:
        # the observed rope under the gripper (seen from above: it may have dropped from a
        # lifted grip); two strands can lie there, so each way takes the one that fits it
        under = at[np.linalg.norm(b[:, :2] - np.asarray(tcp, np.float64)[:2], axis=1) < GRIP_REACH]
        if len(under):
            vote += np.abs(frac - under).min() - np.abs(frac - (1.0 - under)).min()
    if abs(vote) >= GRIP_VOTE:
        return new[::-1].copy() if vote > 0 else new
    fwd = np.linalg.norm(a[0] - b[0]) + np.linalg.norm(a[-1] - b[-1])
    back = np.linalg.norm(a[0] - b[-1]) + np.linalg.norm(a[-1] - b[0])
    return new[::-1].copy() if back < fwd else new


class Regrounding:
    """RopeSim's `reground`: replace world ropes by observed ones, grasps kept."""

    def reground(self, ropes: dict[int, np.ndarray]) -> None:
        """Re-seed world w's rope at `ropes[w]` (M, 3) for each w, at rest, grippers unchanged;
        every gripper that holds the rope holds it again (nearest segments to its TCP, within
        the capture radius when any lies there, else the single nearest one)."""
        if not ropes:
            return
        current = self.particles_all()
        body_q = self.state_0.body_q.numpy().astype(np.float64)
        body_qd = self.state_0.body_qd.numpy()
        for w, pts in ropes.items():
            if not 0 <= w < self.n_worlds:
                raise ValueError(f"reground: no world {w} (the sim has {self.n_worlds})")
            pts = same_direction(
                current[w], validate_particles(pts, f"reground rope {w}"), self._grip_marks(w)
            )
            pts = complete_from_twin(pts, current[w], self.params[w].length)
            start = reseed_points(pts, self.params[w], self.n_seg + 1)
            centres, quats = segment_frames(start)
            base = w * self.bodies_per_world
            body_q[base : base + self.n_seg, :3] = centres
            body_q[base : base + self.n_seg, 3:7] = quats
            body_qd[base : base + self.n_seg] = 0.0
        for state in (self.state_0, self.state_1):
            state.body_q.assign(body_q.astype(np.float32))
            state.body_qd.assign(body_qd)
        for w in ropes:
            self._regrasp(w, body_q)
            self._let_go[w] = [None, None]
        self._push_joints()
        self._update_points()  # the rope's points follow its new capsules (read before a step)

    def _grip_marks(self, w: int) -> list[tuple[np.ndarray, float]]:
        """(TCP, fraction along the rope) where each gripper of world w holds the rope now, or
        where it last let go of it since the start or the last re-seed."""
        marks = []
        for g in range(2):
            if self._grasp_segments[w][g]:
                marks.append(self._grip_mark(w, g))
            elif self._let_go[w][g] is not None:
                marks.append(self._let_go[w][g])
        return marks

    def _regrasp(self, w: int, body_q: np.ndarray) -> None:
        """Gripper grasps of world w on its new rope: the held ones hold again."""
        base = w * self.bodies_per_world
        caps = body_q[base : base + self.n_seg]
        axis = Q.rotate(caps[:, 3:7], Q.Z_AXIS)
        seg_a = caps[:, :3] - self._half[w] * axis
        seg_b = caps[:, :3] + self._half[w] * axis
        held = [bool(self._grasp_segments[w][g]) for g in range(2)]
        for g in range(2):
            self._grasp_segments[w][g] = []
        for g in range(2):
            if not held[g]:
                continue
            tcp = body_q[self._gripper_body[w, g], :3]
            taken = self._grasp_segments[w][1 - g]
            picked = pick_segments(
                tcp, seg_a, seg_b, self.capture_radius, GRASP_JOINTS_PER_GRIPPER, taken
            )
            if not picked:  # the observed rope lies off the gripper: hold its nearest segment
                d = segment_point_distance(seg_a, seg_b, tcp)
                d[list(taken)] = np.inf
                picked = [int(np.argmin(d))]
            self._hold(w, g, picked, body_q)
