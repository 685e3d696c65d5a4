"""Newton rope twin: rigid capsules held together by a direct rod solve, XPBD contacts and grasps.

Each of the S segments is a rigid capsule (position + orientation, Cosserat-style); the rod
kernel (core.sim.kernels.rod_solve) solves the joints between neighbours along the whole chain
at once (compliant bend and twist together with zero stretch up to a stiff axial compliance), and
Newton's XPBD solver does gravity, table and self-contact and the grasps. Rope-rope contact
skips neighbouring capsules that touch by construction. The two grippers are kinematic bodies;
a grasp enables a pre-built fixed joint to the nearest segment(s) with the current relative
pose. One frame (1/30 s) of substeps is captured into a warp graph once (CPU or CUDA) and
replayed; `reset` starts a built sim again from a new rope.

`n_worlds > 1` (or a (W, N, 3) start array) builds one rope per Newton world for batch playback.

The parts: validation (input checks), geometry (initial state, distances), kernels (warp),
model (building the Newton model, a mixin), grasp (grasp, release, slip, a mixin); this module
is the simulator that steps and reads them out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from core.data.conventions import FPS
from core.data.rope_params import RopeParams
from core.sim import quat as Q
from core.sim.geometry import min_segment_distance, prepare_initial, segment_frames
from core.sim.grasp import Grasping
from core.sim.gripper import DEFAULT_CAPTURE_RADIUS, GripperState
from core.sim.kernels import (
    kernels,
    predict_kernel,
    quiet_warp,
    rolling_kernel,
    serialized,
)
from core.sim.model import (
    DEFAULT_COLLIDE_EVERY,
    DEFAULT_CONTACT_MATCHING,
    DEFAULT_ITERATIONS,
    DEFAULT_ROD_PASSES,
    DEFAULT_SUBSTEPS,
    PARKED_POSES,
    ROD_AXIAL_STIFFNESS,
    ROLLING_TIME,
    ModelBuilding,
    default_segments,
)
from core.sim.reground import Regrounding
from core.sim.validation import validate_particles, validate_poses


class RopeSim(ModelBuilding, Grasping, Regrounding):
    """One rope (or W ropes in parallel Newton worlds) with two kinematic grippers.

    particles0: (N, 3) ordered points (any N >= 3; `particles()` returns the same N), or
    (W, N, 3) one start per world. The rest length comes from `params.length`: the polyline is
    resampled to it (centred), lifted above the table and crossings are pulled apart keeping
    which strand is on top. `segments` capsules (default about 5 radii long) carry the physics.
    Per frame `step` moves the grippers from their last command to the new one (linear +
    slerp over the substeps); a gripper that opens releases before the motion, one that closes
    grasps after it (nearest segments within `capture_radius` of its TCP).
    """

    @serialized
    def __init__(
        self,
        particles0: np.ndarray,
        params: RopeParams | Sequence[RopeParams],
        device: str = "cpu",
        *,
        n_worlds: int | None = None,
        substeps: int = DEFAULT_SUBSTEPS,
        iterations: int = DEFAULT_ITERATIONS,
        capture_radius: float = DEFAULT_CAPTURE_RADIUS,
        use_graph: bool = True,
        contact_gap: float | None = None,
        solver_options: dict | None = None,
        segments: int | None = None,
        collide_every: int = DEFAULT_COLLIDE_EVERY,
        rod_passes: int = DEFAULT_ROD_PASSES,
        broad_phase: str | None = None,
        contact_matching: str = DEFAULT_CONTACT_MATCHING,
    ):
        import warp as wp

        quiet_warp()
        starts = np.asarray(particles0, dtype=np.float64)
        if starts.ndim == 2:
            starts = validate_particles(starts)[None]
        elif starts.ndim != 3:
            raise ValueError(f"particles0 must be (N, 3) or (W, N, 3), got {starts.shape}")
        if n_worlds is not None:
            if n_worlds < 1:
                raise ValueError(f"n_worlds must be >= 1, got {n_worlds}")
            if len(starts) == 1:
                starts = np.repeat(starts, n_worlds, axis=0)
            elif len(starts) != n_worlds:
                raise ValueError(f"{len(starts)} start states for n_worlds={n_worlds}")
        self.n_worlds = len(starts)
        plist = [params] * self.n_worlds if isinstance(params, RopeParams) else list(params)
        if len(plist) != self.n_worlds:
            raise ValueError(f"{len(plist)} RopeParams for {self.n_worlds} worlds")
        if iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        if substeps < 2 or substeps % 2:
            raise ValueError(f"substeps must be an even number >= 2, got {substeps}")
        self.params = plist
        self.n_points = starts.shape[1]
        if segments is None:
            segments = default_segments(self.n_points, plist[0])
        if not 2 <= segments <= self.n_points - 1:
            raise ValueError(
                f"segments must be in [2, N - 1 = {self.n_points - 1}], got {segments}"
            )
        if collide_every < 1 or substeps % collide_every:
            raise ValueError(f"collide_every ({collide_every}) must divide substeps ({substeps})")
        self.n_seg = int(segments)
        self.collide_every = int(collide_every)
        if rod_passes < 1:
            raise ValueError(f"rod_passes must be >= 1, got {rod_passes}")
        self.rod_passes = int(rod_passes)
        self.substeps = substeps
        self.iterations = iterations
        self.capture_radius = capture_radius
        self.frame_dt = 1.0 / FPS
        self.device = wp.get_device(device)
        self.start_points = self._prepare_starts(starts)
        self._contact_gap = contact_gap
        self._solver_options = dict(solver_options or {})
        self._broad_phase = broad_phase
        self._contact_matching = contact_matching
        self._build()
        self._initial = (  # what reset() restores besides the rope: joints as built
            self._joint_child.copy(),
            self._joint_X_p.copy(),
            self._joint_X_c.copy(),
            self._joint_enabled.copy(),
            self.state_0.body_q.numpy().copy(),
        )
        self.graph = None
        if use_graph:
            self._capture()
        self.reset()

    @serialized
    def reset(self, particles0: np.ndarray | None = None) -> None:
        """Start again from `particles0` ((N, 3), or (W, N, 3) one per world; None: the start
        it was built with) without rebuilding the model or recapturing the frame graph: the rope
        at rest there, grippers parked and open, no grasps. A reset sim plays exactly (bit for
        bit, on the CPU) as one built from that start (tests/sim/test_playback.py)."""
        if particles0 is not None:
            self.start_points = self._prepare_starts(particles0)
        child, xp, xc, enabled, body_q = self._initial
        self._joint_child[:] = child
        self._joint_X_p[:] = xp
        self._joint_X_c[:] = xc
        self._joint_enabled[:] = enabled
        q = body_q.copy()
        for w in range(self.n_worlds):
            centres, quats = segment_frames(self.start_points[w])
            base = w * self.bodies_per_world
            q[base : base + self.n_seg] = np.concatenate([centres, quats], axis=1)
        for state in (self.state_0, self.state_1):
            state.body_q.assign(q)
            state.body_qd.zero_()
            state.clear_forces()
        self._gripper_cmd = np.repeat(PARKED_POSES[None], self.n_worlds, axis=0)
        self._closed = np.zeros((self.n_worlds, 2), dtype=bool)
        self._grasp_segments: list[list[list[int]]] = [[[], []] for _ in range(self.n_worlds)]
        self._slid = np.zeros((self.n_worlds, 2))  # rope slid through each grip since its grasp
        # per world and gripper: (TCP, fraction along the rope) where it last let go, or None
        self._let_go: list[list[tuple[np.ndarray, float] | None]] = [
            [None, None] for _ in range(self.n_worlds)
        ]
        # per world: gripper distance up to which no grip can need to slide (inf: not both held)
        self._slip_free = np.full(self.n_worlds, np.inf)
        self._slip_dirty: set[int] = set()
        self._push_joints()
        self._write_gripper_targets(self._gripper_cmd, self._gripper_cmd)
        self._teleport_grippers(self._gripper_cmd)
        self._update_points()

    def _prepare_starts(self, particles0: np.ndarray) -> np.ndarray:
        """(W, n_seg + 1, 3) capsule joint points from (N, 3) or (W, N, 3) start particles."""
        starts = np.asarray(particles0, dtype=np.float64)
        if starts.ndim == 2:
            starts = np.repeat(validate_particles(starts)[None], self.n_worlds, axis=0)
        if starts.shape[0] != self.n_worlds or starts.shape[1:] != (self.n_points, 3):
            raise ValueError(
                f"reset needs ({self.n_points}, 3) or ({self.n_worlds}, {self.n_points}, 3) "
                f"particles, got {starts.shape}"
            )
        return np.stack(
            [
                prepare_initial(validate_particles(s, f"particles0[{w}]"), p, self.n_seg + 1)
                for w, (s, p) in enumerate(zip(starts, self.params, strict=True))
            ]
        )

    # -- stepping ---------------------------------------------------------------------------

    def _simulate_frame(self) -> None:
        import warp as wp

        set_poses, _, _, slide = kernels()
        dt = self.frame_dt / self.substeps
        for k in range(self.substeps):
            alpha = (k + 1) / self.substeps
            wp.launch(
                set_poses,
                dim=2 * self.n_worlds,
                inputs=[
                    self._pose_a,
                    self._pose_b,
                    alpha,
                    1.0 / self.frame_dt,
                    self._gripper_ids,
                    self.state_0.body_q,
                    self.state_0.body_qd,
                ],
                device=self.device,
            )
            wp.launch(
                slide,
                dim=len(self._grasp_joint_ids),
                inputs=[self._xp_a, self._xp_b, alpha, self._grasp_joint_ids],
                outputs=[self.model.joint_X_p],
                device=self.device,
            )
            # One XPBD substep: contacts found at the substep's start (friction holds the
            # contact points found there), the rod's joints solved on the predicted poses and
            # applied as velocity (integrate then moves the bodies exactly there), then XPBD's
            # integrate, contacts and grasps. The rod's correction enters the positions once,
            # inside the step whose friction resists it.
            if k % self.collide_every == 0:
                self.pipeline.collide(self.state_0, self.contacts)
            self._rod(dt)
            self.state_0.clear_forces()
            self.solver.step(self.state_0, self.state_1, self.control, self.contacts, dt)
            self.state_0, self.state_1 = self.state_1, self.state_0
            wp.launch(
                rolling_kernel(),
                dim=len(self._roll_ids),
                inputs=[self._roll_ids, self._roll_z, math.exp(-dt / ROLLING_TIME)],
                outputs=[self.state_0.body_q, self.state_0.body_qd],
                device=self.device,
            )
        self._update_points()

    def _rod(self, dt: float) -> None:
        """The rod kernel on the predicted poses of the current state (every rope's joints):
        its corrections go into the velocities only (state_0.body_q stays where it was)."""
        import warp as wp

        _, _, rod_solve, _ = kernels()
        wp.launch(
            predict_kernel(),
            dim=self.model.body_count,
            inputs=[
                self.state_0.body_q,
                self.state_0.body_qd,
                self.model.body_com,
                self.model.body_inertia,
                self.model.body_inv_inertia,
                self.model.body_inv_mass,
                self.model.body_world,
                self.model.gravity,
                dt,
            ],
            outputs=[self._pred_q],
            device=self.device,
        )
        wp.launch(
            rod_solve,
            dim=self.n_worlds,
            inputs=[
                self._pred_q,
                self.state_0.body_qd,
                self.model.body_inv_mass,
                self.model.body_inv_inertia,
                self._pinned_wp,
                self._seg_wp,
                self._rod_wp,
                self.n_seg,
                self.bodies_per_world,
                self.rod_passes,
                ROD_AXIAL_STIFFNESS,
                dt,
                *self._rod_scratch,
            ],
            device=self.device,
        )

    def _update_points(self) -> None:
        """Resample every rope's points from its capsules into `_points` (part of the frame)."""
        import warp as wp

        _, rope_points, _, _ = kernels()
        wp.launch(
            rope_points,
            dim=self.n_worlds * self.n_points,
            inputs=[
                self.state_0.body_q,
                self._seg_wp,
                self.n_points,
                self.n_seg,
                self.bodies_per_world,
            ],
            outputs=[self._points],
            device=self.device,
        )

    def _write_gripper_targets(self, start: np.ndarray, end: np.ndarray) -> None:
        """Gripper poses at the frame's start and end, (W, 2, 8) commands each, in one copy."""
        if self._poses_host is not None:  # CPU: write into the warp array's own memory
            self._poses_host[0] = start[..., :7].reshape(-1, 7)
            self._poses_host[1] = end[..., :7].reshape(-1, 7)
        else:
            both = np.stack([start[..., :7], end[..., :7]]).reshape(-1, 7)
            self._poses_wp.assign(both.astype(np.float32))

    def _teleport_grippers(self, cmd: np.ndarray) -> None:
        q = self.state_0.body_q.numpy().copy()
        pose = np.concatenate([cmd[..., :3], cmd[..., 3:7]], axis=-1)
        for w in range(self.n_worlds):
            for g in range(2):
                q[self._gripper_body[w, g]] = pose[w, g]
        self.state_0.body_q.assign(q)
        self.state_1.body_q.assign(q)

    def _run_frame(self) -> None:
        import warp as wp

        if self.graph is not None:
            wp.capture_launch(self.graph)
        else:
            self._simulate_frame()

    @serialized
    def step(self, poses16: np.ndarray) -> None:
        """Advance one 30 Hz frame; grippers move from their last command to `poses16`.

        poses16: (16,) for every world alike, or (W, 16) one row per world.
        """
        poses = validate_poses(poses16)
        if poses.ndim == 1:
            poses = np.broadcast_to(poses, (self.n_worlds, 16))
        if poses.shape != (self.n_worlds, 16):
            raise ValueError(f"poses must be (16,) or ({self.n_worlds}, 16), got {poses.shape}")
        cmd = poses.reshape(self.n_worlds, 2, 8)
        self._releases(cmd[..., 7])
        slipping = self._slips(cmd)
        self._write_gripper_targets(self._gripper_cmd, cmd)
        self._run_frame()
        if slipping:  # the slide is done: later frames hold the grasps where it ended
            self._xp_a.assign(self._xp_b)
        self._gripper_cmd = cmd.copy()
        self._grasps(cmd[..., 7])

    @serialized
    def set_grippers(self, poses16: np.ndarray) -> None:
        """Put both grippers at `poses16` at once (no motion), then apply its grasp commands."""
        poses = validate_poses(poses16)
        if poses.ndim == 1:
            poses = np.broadcast_to(poses, (self.n_worlds, 16))
        cmd = poses.reshape(self.n_worlds, 2, 8).copy()
        self._releases(cmd[..., 7])
        self._gripper_cmd = cmd
        self._write_gripper_targets(cmd, cmd)
        self._teleport_grippers(cmd)
        self._grasps(cmd[..., 7])

    @serialized
    def settle(self, seconds: float = 1.0) -> np.ndarray:
        """Let the rope come to rest (gravity, table, self-contact) with the grippers held still.

        Returns the particles of world 0 (N, 3); `particles_all()` has every world.
        """
        frames = int(round(seconds * FPS))
        self._write_gripper_targets(self._gripper_cmd, self._gripper_cmd)
        for _ in range(frames):
            self._run_frame()
        return self.particles()

    # -- read-out ---------------------------------------------------------------------------

    @serialized
    def particles_all(self) -> np.ndarray:
        """(W, N, 3) float32 rope points of every world (capsule endpoints, averaged at joints)."""
        return self._points.numpy().reshape(self.n_worlds, self.n_points, 3).copy()

    @serialized
    def segment_axes(self, world: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Capsule centrelines of a world: start points (M, 3) and end points (M, 3)."""
        base = world * self.bodies_per_world
        caps = self.state_0.body_q.numpy()[base : base + self.n_seg].astype(np.float64)
        axis = Q.rotate(caps[:, 3:7], Q.Z_AXIS)
        h = self._half[world]
        return caps[:, :3] - h * axis, caps[:, :3] + h * axis

    def min_strand_distance(self, world: int = 0) -> float:
        """Smallest distance between non-neighbouring capsule centrelines (>= 2 r: no overlap)."""
        a, b = self.segment_axes(world)
        return min_segment_distance(a, b, self.params[world].radius)

    def particles(self) -> np.ndarray:
        """(N, 3) float32 rope points of world 0, ordered end to end."""
        return self.particles_all()[0]

    def gripper_state(self, world: int = 0) -> GripperState:
        """Commanded gripper poses (2,7 xyz+xyzw), openness (2,), grasp flags (2,) of a world."""
        cmd = self._gripper_cmd[world]
        grasped = np.array([bool(self._grasp_segments[world][g]) for g in range(2)])
        return GripperState(
            poses=np.concatenate([cmd[:, :3], cmd[:, 3:7]], axis=1).copy(),
            openness=cmd[:, 7].copy(),
            grasped=grasped,
        )

    def gripper_commands(self) -> np.ndarray:
        """(W, 2, 8) last gripper command of every world."""
        return self._gripper_cmd.copy()

    def grasped_all(self) -> np.ndarray:
        """(W, 2) bool: which grippers hold a segment, per world."""
        return np.array([[bool(s) for s in world] for world in self._grasp_segments])

    def grasped_segments(self, world: int = 0) -> list[list[int]]:
        """Segment indices held by each gripper of a world (empty when not grasping)."""
        return [list(s) for s in self._grasp_segments[world]]
