"""How the rope twin is built in Newton: free capsules per world (the rod kernel joins them),
the grippers and their (disabled) grasp joints, the collision pipeline, the warp arrays the
kernels use, and the graph capture of one frame. A part of RopeSim (a mixin: it sets up the
sim's model state).
"""

from __future__ import annotations

import warnings

import numpy as np

from core.data.rope_params import RopeParams
from core.sim.geometry import segment_frames

DEFAULT_SUBSTEPS = 10
DEFAULT_ITERATIONS = 2
DEFAULT_COLLIDE_EVERY = 5
DEFAULT_CONTACT_MATCHING = "sticky"
CONTACT_SKIN = 0.15  # contact skin per capsule, fraction of the radius (absorbs solver slop)
DEFAULT_ROD_PASSES = 1
# [N] axial stiffness EA of the rod kernel's joints: 0.06 % stretch under a 0.3 N hanging rope's
# weight, and a regular linear system where two grips hold a straight rope taut
ROD_AXIAL_STIFFNESS = 500.0
# [s] a capsule lying on the table loses its spin about its own axis with this time constant
# (core.sim.kernels.rolling_kernel): without it a rope pushed sideways rolled away on its capsules
# (a straight rope_a thrown sideways at 0.25 m/s went 113 mm instead of sliding 5 mm to a stop)
ROLLING_TIME = 0.005
GRASP_JOINTS_PER_GRIPPER = 2
PARKED_POSES = np.array(
    [[-0.6, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 1.0], [0.6, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 1.0]]
)


SEGMENT_RADII = 5.0  # capsule length in radii (docs/benchmarks.md "Simulation": 3 cost 1.6x)


def default_segments(n_points: int, params: RopeParams) -> int:
    """Capsule count near L / (SEGMENT_RADII r) that divides the N - 1 particle intervals (at
    least 8): every k-th particle sits on a joint and the others on straight capsule axes, so
    the particles' polyline is exactly as long as the rope (no chord cut across a bent joint)."""
    target = params.length / (SEGMENT_RADII * params.radius)
    intervals = n_points - 1
    fits = [d for d in range(8, intervals + 1) if intervals % d == 0] or [intervals]
    return int(min(fits, key=lambda d: abs(np.log(d / target))))


class ModelBuilding:
    """RopeSim's Newton model: `_build` (all worlds) from `_world_builder` (one rope)."""

    def _gap(self, p: RopeParams) -> float:
        """Newton's contact gap of a rope's capsules [m]: contacts are found this far apart."""
        return self._contact_gap if self._contact_gap is not None else max(0.002, 0.5 * p.radius)

    def _world_builder(self, pts: np.ndarray, p: RopeParams):
        import newton
        import warp as wp

        b = newton.ModelBuilder()
        seg = p.length / self.n_seg
        half = 0.5 * seg
        gap = self._gap(p)
        b.rigid_gap = gap
        volume = np.pi * p.radius**2 * seg + 4.0 / 3.0 * np.pi * p.radius**3
        cfg = newton.ModelBuilder.ShapeConfig(
            density=p.mass_per_m * seg / volume,
            mu=p.friction,
            gap=gap,
            margin=CONTACT_SKIN * p.radius,
        )
        centres, quats = segment_frames(pts)
        # free capsules: the rod kernel (core.sim.kernels.rod_solve) holds them together
        bodies = [
            b.add_body(
                xform=wp.transform(wp.vec3(*centres[i]), wp.quat(*quats[i])), label=f"seg{i}"
            )
            for i in range(self.n_seg)
        ]
        shapes = [
            b.add_shape_capsule(body, radius=p.radius, half_height=half, cfg=cfg) for body in bodies
        ]
        # capsules closer along the rope than their diameter touch by construction: filter them
        reach = max(2, int(np.ceil(2.0 * p.radius / seg + 1.0 + 1e-9)))
        for i in range(self.n_seg):
            for k in range(1, reach + 1):
                if i + k < self.n_seg:
                    b.add_shape_collision_filter_pair(shapes[i], shapes[i + k])
        grippers = []
        for g in range(2):
            grippers.append(
                b.add_body(
                    xform=wp.transform(
                        wp.vec3(*PARKED_POSES[g, :3]), wp.quat(*PARKED_POSES[g, 3:7])
                    ),
                    mass=0.0,
                    is_kinematic=True,
                    label=f"gripper{g}",
                )
            )
        grasp = []
        with warnings.catch_warnings():  # the disabled grasp joints all start on segment 0
            warnings.simplefilter("ignore")
            for g in range(2):
                for _ in range(GRASP_JOINTS_PER_GRIPPER):
                    grasp.append(b.add_joint_fixed(grippers[g], bodies[0], enabled=False))
        # each world's own table, with that rope's friction: a plane shared by the batch (mean
        # friction) made one world's playback depend on its neighbours' parameters
        b.add_ground_plane(cfg=newton.ModelBuilder.ShapeConfig(mu=p.friction))
        return b, bodies, grippers, grasp, half

    def _build(self) -> None:
        import newton
        import warp as wp

        main = newton.ModelBuilder()
        self._half = []
        same = all(p == self.params[0] for p in self.params) and np.all(
            self.start_points == self.start_points[0]
        )
        if same:  # identical ropes: one batched replicate instead of a Python loop
            wb, _, grippers, grasp, half = self._world_builder(self.start_points[0], self.params[0])
            self.bodies_per_world = wb.body_count
            self.joints_per_world = wb.joint_count
            self._local_grippers = grippers
            self._local_grasp = grasp
            main.replicate(wb, self.n_worlds)
            self._half = [half] * self.n_worlds
        else:
            for w in range(self.n_worlds):
                wb, _, grippers, grasp, half = self._world_builder(
                    self.start_points[w], self.params[w]
                )
                body_off = main.body_count
                joint_off = main.joint_count
                main.begin_world()
                main.add_builder(wb)
                main.end_world()
                if w == 0:
                    self.bodies_per_world = main.body_count
                    self.joints_per_world = main.joint_count
                    self._local_grippers = grippers
                    self._local_grasp = grasp
                if body_off != w * self.bodies_per_world or joint_off != w * self.joints_per_world:
                    raise ValueError("every rope of a batch needs the same segment count")
                self._half.append(half)
        self.model = main.finalize(device=self.device)
        self.solver = newton.solvers.SolverXPBD(
            self.model, iterations=self.iterations, **self._solver_options
        )
        self.state_0 = self.model.state()
        self.state_1 = self.model.state()
        self.control = self.model.control()
        per_world = self.n_seg * 6 + 16
        self.pipeline = newton.CollisionPipeline(
            self.model,
            rigid_contact_max=per_world * self.n_worlds,
            broad_phase=self._broad_phase,
            contact_matching=self._contact_matching,
        )
        self.contacts = self.pipeline.contacts()
        gid = np.array(
            [
                [w * self.bodies_per_world + g for g in self._local_grippers]
                for w in range(self.n_worlds)
            ],
            dtype=np.int32,
        )
        self._gripper_body = gid
        self._gripper_ids = wp.array(gid.reshape(-1), dtype=int, device=self.device)
        # gripper poses at the frame's start (first half) and end (second half): one copy a frame
        self._poses_wp = wp.zeros(4 * self.n_worlds, dtype=wp.transform, device=self.device)
        self._pose_a = self._poses_wp[: 2 * self.n_worlds]
        self._pose_b = self._poses_wp[2 * self.n_worlds :]
        self._poses_host = (  # on the CPU a numpy view of the same memory: no copy call a frame
            self._poses_wp.numpy().reshape(2, 2 * self.n_worlds, 7) if self.device.is_cpu else None
        )
        seg = 2.0 * np.array(self._half)
        self._seg_wp = wp.array(seg.astype(np.float32), device=self.device)
        # per rope: bend and twist compliance of one joint [rad / N m], damping time [s]
        rod = [
            [s / p.bend_stiffness, s / p.twist_stiffness, p.damping]
            for s, p in zip(seg, self.params, strict=True)
        ]
        self._rod_wp = wp.array(np.array(rod, dtype=np.float32), dtype=wp.vec3, device=self.device)
        rows = self.n_worlds * self.n_seg  # scratch of the rod kernel's block elimination
        self._rod_scratch = [
            wp.zeros(rows, dtype=wp.spatial_matrix, device=self.device),
            wp.zeros(rows, dtype=wp.spatial_matrix, device=self.device),
            wp.zeros(rows, dtype=wp.spatial_vector, device=self.device),
            wp.zeros(rows, dtype=wp.spatial_vector, device=self.device),
        ]
        # the rod kernel's working copy of the poses: predicted by integrate, then solved
        self._pred_q = wp.zeros(self.model.body_count, dtype=wp.transform, device=self.device)
        # rolling resistance: every rope capsule, touching the table below radius + contact gap
        per_world = self.bodies_per_world
        ids = [w * per_world + i for w in range(self.n_worlds) for i in range(self.n_seg)]
        touch = [p.radius + self._gap(p) for p in self.params for _ in range(self.n_seg)]
        self._roll_ids = wp.array(np.array(ids, dtype=np.int32), dtype=int, device=self.device)
        self._roll_z = wp.array(np.array(touch, dtype=np.float32), dtype=float, device=self.device)
        self._pinned = np.zeros(self.model.body_count, dtype=np.int32)
        self._pinned_wp = wp.array(self._pinned, dtype=int, device=self.device)
        self._points = wp.zeros(self.n_worlds * self.n_points, dtype=wp.vec3, device=self.device)
        self._joint_child = self.model.joint_child.numpy().copy()
        self._joint_X_p = self.model.joint_X_p.numpy().copy()
        self._joint_X_c = self.model.joint_X_c.numpy().copy()
        self._joint_enabled = self.model.joint_enabled.numpy().copy()
        grasp_local = self._local_grasp
        gj = np.array(
            [w * self.joints_per_world + j for w in range(self.n_worlds) for j in grasp_local],
            dtype=np.int32,
        )
        self._grasp_jids = gj
        self._grasp_joint_ids = wp.array(gj, dtype=int, device=self.device)
        self._xp_a = wp.array(self._joint_X_p[gj], dtype=wp.transform, device=self.device)
        self._xp_b = wp.array(self._joint_X_p[gj], dtype=wp.transform, device=self.device)

    def _capture(self) -> None:
        import warp as wp

        self._simulate_frame()  # warm up (kernel compile, allocations) before capture
        with wp.ScopedCapture(device=self.device) as cap:
            self._simulate_frame()
        self.graph = cap.graph
