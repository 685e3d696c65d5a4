"""Grasping in the rope twin: closing grippers hold the nearest segments with fixed joints,
opening ones let go, and grips slide along the rope where two grips would stretch it (a
friction-limited grip). A part of RopeSim (a mixin over its host-side joint arrays).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from core.sim import quat as Q
from core.sim.gripper import SLIP_STRETCH, SLIP_TOLERANCE, is_closed, pick_segments
from core.sim.model import GRASP_JOINTS_PER_GRIPPER

SLIP_MAX_SEGMENTS = 1.5  # a grip slides at most this many segments before it moves on
SLIP_MAX_HANDOVERS = 6  # segments a grip may let go of in one frame


def slide_length(ends: Sequence[np.ndarray], axes: Sequence[np.ndarray], allowed: float):
    """How far two grips slide their rope ends inward (along `axes`) to come `allowed` apart.

    Solves |(e1 + s a1) - (e0 + s a0)| = allowed for the smallest s >= 0. Returns (s, reached):
    where sliding cannot bring the ends that close (the rope bends away at a grip, or the grippers
    moved across it), s is the closest approach and reached is False.
    """
    delta = np.asarray(ends[1]) - np.asarray(ends[0])
    w = np.asarray(axes[1]) - np.asarray(axes[0])
    ww, dw, dd = float(w @ w), float(delta @ w), float(delta @ delta)
    if dd <= allowed * allowed:
        return 0.0, True
    if ww < 1e-12:
        return 0.0, False
    disc = dw * dw - ww * (dd - allowed * allowed)
    if disc < 0.0:
        return max(0.0, -dw / ww), False
    root = (-dw - np.sqrt(disc)) / ww
    return (root, True) if root >= 0.0 else (0.0, False)


class Grasping:
    """RopeSim's grasp, release and slip logic (works on its joint arrays, pushes them to the
    model in `_push_joints`)."""

    def _releases(self, openness: np.ndarray) -> None:
        opening = self._closed & ~is_closed(openness, self._closed)  # all worlds at once
        if not opening.any():
            return
        for w, g in zip(*(i.tolist() for i in np.nonzero(opening)), strict=True):
            self._closed[w, g] = False
            if self._grasp_segments[w][g]:  # where it let go: a re-seed's direction (reground)
                self._let_go[w][g] = self._grip_mark(w, g)
            for k in range(GRASP_JOINTS_PER_GRIPPER):
                self._joint_enabled[self._grasp_joint(w, g, k)] = False
            self._grasp_segments[w][g] = []
            self._slid[w, g] = 0.0
            self._slip_dirty.add(w)
        self._push_joints()

    def _grasps(self, openness: np.ndarray) -> None:
        closing = ~self._closed & is_closed(openness, self._closed)  # all worlds at once
        want = list(zip(*(i.tolist() for i in np.nonzero(closing)), strict=True))
        if not want:
            return
        body_q = self.state_0.body_q.numpy().astype(np.float64)
        for w, g in want:
            self._closed[w, g] = True
            base = w * self.bodies_per_world
            caps = body_q[base : base + self.n_seg]
            axis = Q.rotate(caps[:, 3:7], Q.Z_AXIS)
            h = self._half[w]
            seg_a = caps[:, :3] - h * axis
            seg_b = caps[:, :3] + h * axis
            grip = body_q[self._gripper_body[w, g]]
            picked = pick_segments(
                grip[:3],
                seg_a,
                seg_b,
                self.capture_radius,
                max_segments=GRASP_JOINTS_PER_GRIPPER,
                taken=self._grasp_segments[w][1 - g],
            )
            self._hold(w, g, picked, body_q)
        self._push_joints()

    def _grip_mark(self, w: int, g: int) -> tuple[np.ndarray, float]:
        """Gripper g of world w's TCP and where the segments it holds lie along the rope (a
        fraction of its length)."""
        held = (float(np.mean(self._grasp_segments[w][g])) + 0.5) / self.n_seg
        return self._gripper_cmd[w, g, :3].copy(), held

    def _grasp_joint(self, w: int, g: int, k: int) -> int:
        return w * self.joints_per_world + self._local_grasp[g * GRASP_JOINTS_PER_GRIPPER + k]

    def _hold(self, w: int, g: int, segments: list[int], body_q: np.ndarray) -> None:
        """Gripper g of world w holds `segments` where they are now (fixed joints, current pose)."""
        base = w * self.bodies_per_world
        grip = body_q[self._gripper_body[w, g]]
        qg_inv = Q.conjugate(grip[3:7])
        self._grasp_segments[w][g] = list(segments)
        self._slid[w, g] = 0.0
        self._slip_dirty.add(w)
        for k in range(GRASP_JOINTS_PER_GRIPPER):
            j = self._grasp_joint(w, g, k)
            if k >= len(segments):
                self._joint_enabled[j] = False
                continue
            cap = body_q[base + segments[k]]
            # relative pose of the segment in the gripper frame: X_p = inv(T_g) * T_seg
            rel_p = Q.rotate(qg_inv, cap[:3] - grip[:3])
            rel_q = Q.multiply(qg_inv, cap[3:7])
            self._joint_child[j] = base + segments[k]
            self._joint_X_p[j] = np.concatenate([rel_p, rel_q])
            self._joint_X_c[j] = np.array([0, 0, 0, 0, 0, 0, 1.0])
            self._joint_enabled[j] = True

    def _inner_end(self, w: int, g: int, inward: float, pose: np.ndarray):
        """Where the rope leaves gripper g towards the other one (gripper at `pose`): the inner
        end of its innermost held segment (world point) and that segment's inward axis."""
        segs = self._grasp_segments[w][g]
        k = int(np.argmax([inward * s for s in segs]))
        xp = self._joint_X_p[self._grasp_joint(w, g, k)]
        axis = Q.rotate(xp[3:7], np.array([0.0, 0.0, inward]))
        local = xp[:3] + self._half[w] * axis
        return pose[:3] + Q.rotate(pose[3:7], local), Q.rotate(pose[3:7], axis)

    def _hand_over(self, w: int, g: int, inward: float, body_q: np.ndarray) -> None:
        """Gripper g lets its innermost segment go and holds the next one outward instead."""
        nxt = [s - int(inward) for s in self._grasp_segments[w][g]]
        self._hold(w, g, [s for s in nxt if 0 <= s < self.n_seg], body_q)

    def _slips(self, cmd: np.ndarray) -> bool:
        """Let the rope slide through the fingers where the two grips would stretch it.

        Both grippers rigidly holding one inextensible rope cannot move apart further than the
        rope between them: XPBD then fights the locked joints without bound and diverges. A real
        grip is friction-limited, so for the coming frame (gripper targets `cmd` (W, 2, 8)) the
        held segments slide inward along the rope as far as that closes the excess (both grips
        alike, spread over the substeps); after a full segment, or where the rope bends away so
        sliding cannot help, a grip lets its inner segment go and holds the next one outward
        (that one bends freely); off the rope's end it lets go. Returns whether any grip slides.
        """
        worlds = self._worlds_to_slip(cmd)
        if not worlds:
            return False
        self._slip_dirty.update(worlds)
        cache: list[np.ndarray] = []

        def body_q() -> np.ndarray:  # read back only when a grip hands over
            if not cache:
                cache.append(self.state_0.body_q.numpy().astype(np.float64))
            return cache[0]

        old = self._joint_X_p[self._grasp_jids].copy()
        handed = np.zeros((self.n_worlds, 2), dtype=bool)
        slipping = False
        for w in worlds:
            slipping |= self._slip_world(w, cmd[w], body_q, handed)
        if handed.any():  # re-held joints start at their new pose: nothing to slide from
            new = self._joint_X_p[self._grasp_jids]
            per = 2 * GRASP_JOINTS_PER_GRIPPER
            for w, g in zip(*np.nonzero(handed), strict=True):
                i0 = w * per + g * GRASP_JOINTS_PER_GRIPPER
                old[i0 : i0 + GRASP_JOINTS_PER_GRIPPER] = new[i0 : i0 + GRASP_JOINTS_PER_GRIPPER]
        if handed.any() or slipping:
            self._push_joints(xp_start=old if slipping else None)
        return slipping

    def _worlds_to_slip(self, cmd: np.ndarray) -> list[int]:
        """Worlds where both grippers hold and the targets `cmd` may stretch the rope, or a grip
        has slid a full segment (an exact pre-filter, all worlds at once: each inner rope end
        lies within its reach of the gripper, so targets closer than `_slip_free` leave nothing
        to slide)."""
        for w in self._slip_dirty:
            self._slip_free[w] = self._slip_free_distance(w)
        self._slip_dirty.clear()
        apart = np.linalg.norm(cmd[:, 0, :3] - cmd[:, 1, :3], axis=1)
        seg_all = 2.0 * np.asarray(self._half)
        due = (self._slid >= seg_all[:, None] - 1e-9).any(axis=1)
        return [
            w
            for w in np.flatnonzero((apart > self._slip_free) | due).tolist()
            if all(self._grasp_segments[w][g] for g in range(2))
        ]

    def _slip_world(
        self,
        w: int,
        cmd_w: np.ndarray,
        body_q: Callable[[], np.ndarray],
        handed: np.ndarray,
    ) -> bool:
        """Slide world w's grips for targets `cmd_w` (2, 8), handing segments over where sliding
        cannot help (marked in `handed` (W, 2)); returns whether a grip slid."""
        seg = 2.0 * self._half[w]
        lo = self._lower_grip(w)
        inward = np.where(np.arange(2) == lo, 1.0, -1.0)  # +z of the segment points inward
        pose = [np.concatenate([cmd_w[g, :3], cmd_w[g, 3:7]]) for g in range(2)]
        for g in range(2):  # rope slid a full segment since the grasp: hold the next one out
            if self._slid[w, g] >= seg - 1e-9:
                self._hand_over(w, g, inward[g], body_q())
                handed[w, g] = True
        slipping = False
        for _ in range(SLIP_MAX_HANDOVERS):
            if not all(self._grasp_segments[w][g] for g in range(2)):
                break  # slid off the rope's end: that gripper holds nothing now
            slid, reached = self._slide_grips(w, lo, inward, pose)
            slipping |= slid
            if reached:
                break
            # sliding along the held segments cannot take up the pull (the rope bends away
            # at a grip): let the innermost segments go, they bend freely, and check again
            for g in range(2):
                self._hand_over(w, g, inward[g], body_q())
                handed[w, g] = True
        return slipping

    def _slide_grips(
        self, w: int, lo: int, inward: np.ndarray, pose: list[np.ndarray]
    ) -> tuple[bool, bool]:
        """Shift both grips of world w inward (at most SLIP_MAX_SEGMENTS since the grasp) to
        take up the rope's excess between them: (whether any slid, whether that was enough)."""
        seg = 2.0 * self._half[w]
        allowed = self._allowed_span(w, lo)
        inner = [self._inner_end(w, g, inward[g], pose[g]) for g in range(2)]
        ends, axes = zip(*inner, strict=True)
        step, reached = slide_length(ends, axes, allowed)
        slid = False
        for g in range(2):
            sg = min(step, SLIP_MAX_SEGMENTS * seg - self._slid[w, g])
            reached &= sg >= step - 1e-12
            if sg <= 0.0:
                continue
            # the held segments move together (a rigid shift keeps their joint closed)
            shift = sg * Q.rotate(Q.conjugate(pose[g][3:7]), axes[g])
            for k in range(len(self._grasp_segments[w][g])):
                self._joint_X_p[self._grasp_joint(w, g, k)][:3] += shift
            self._slid[w, g] += sg
            slid = True
        return slid, reached

    def _lower_grip(self, w: int) -> int:
        """Which gripper of world w holds the segments nearer the rope's start (0 or 1)."""
        return 0 if min(self._grasp_segments[w][0]) < min(self._grasp_segments[w][1]) else 1

    def _allowed_span(self, w: int, lo: int) -> float:
        """How far apart world w's inner rope ends may be: the free segments between the two
        grips, slightly stretched, plus a tolerance."""
        seg = 2.0 * self._half[w]
        apart = abs(max(self._grasp_segments[w][lo]) - min(self._grasp_segments[w][1 - lo]))
        return (apart - 1) * seg * (1.0 + SLIP_STRETCH) + SLIP_TOLERANCE * self.params[w].radius

    def _slip_free_distance(self, w: int) -> float:
        """Gripper distance below which world w's two grips cannot stretch the rope between
        them (`_slips` would do nothing): the rope allowed between the held segments less how
        far each inner end can lie from its gripper. inf when not both grips hold."""
        if not all(self._grasp_segments[w][g] for g in range(2)):
            return float("inf")
        allowed = self._allowed_span(w, self._lower_grip(w))
        reach = [
            max(
                float(np.linalg.norm(self._joint_X_p[self._grasp_joint(w, g, k)][:3]))
                for k in range(len(self._grasp_segments[w][g]))
            )
            + self._half[w]
            for g in range(2)
        ]
        return allowed - reach[0] - reach[1]

    def _push_joints(self, xp_start: np.ndarray | None = None) -> None:
        """Copy the host joint arrays to the model; grasp poses slide from `xp_start` if given."""
        import newton

        self.model.joint_child.assign(self._joint_child)
        self.model.joint_X_p.assign(self._joint_X_p.astype(np.float32))
        xp = self._joint_X_p[self._grasp_jids].astype(np.float32)
        self._xp_b.assign(xp)
        self._xp_a.assign(xp if xp_start is None else xp_start.astype(np.float32))
        self.model.joint_X_c.assign(self._joint_X_c.astype(np.float32))
        self.model.joint_enabled.assign(self._joint_enabled)
        self._pinned[:] = 0
        for w in range(self.n_worlds):
            for g in range(2):
                for seg in self._grasp_segments[w][g]:
                    self._pinned[w * self.bodies_per_world + seg] = 1
        self._pinned_wp.assign(self._pinned)
        self.solver.notify_model_changed(newton.ModelFlags.JOINT_PROPERTIES)
