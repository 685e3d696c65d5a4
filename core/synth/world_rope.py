"""The generator's world rope: Newton's VBD cable, finer than the twin, with hidden parameters.

The twin (core.sim) is a chain of about L / 5r capsules (XPBD contacts and grasps, its own rod
kernel) with the dataset's catalogue parameters. The world is a different model:
`ModelBuilder.add_rod` capsules joined by rod joints (stretch, shear, bend, twist) solved by
`SolverVBD`, at `SEGMENT_FACTOR` segments per twin capsule (`world_segments`), with its own
parameters drawn around the catalogue values (`draw_world_params`) and kept only in the demo's
ground truth. Grippers are kinematic bodies; a closing gripper holds the rope segments between
its finger pads with ball joints built disabled and enabled at the grasp (each segment's centre
held where it was in the gripper's frame at that moment), and lets go when it opens. Ball, not
fixed: VBD's fixed joint holds the two bodies' relative rotation *at rest* (their poses when the
model was built), not the one at the grasp, and flung the rope at 0.6-3 m/s on every grasp;
held centres in a row keep the rope's direction through the grip.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from core.data.rope_params import RopeParams
from core.sim.gripper import DEFAULT_CAPTURE_RADIUS, is_closed, segment_point_distance
from core.sim.kernels import rolling_kernel

FPS = 30.0
SEGMENT_FACTOR = 4  # world segments per twin segment (at least 4, as the fidelity work asks)
SUBSTEPS = 20
# VBD's stretch is iteration-limited: with 5 iterations over 4 x 53 segments a rope dragged by
# one end stretched 3.5 % (6.8 % near the grip) and stayed 1.1 % long after the release; at
# 4 x 33 segments and 15 iterations it peaks at 0.8 % for the same wall time
# (tests/synth/test_world_rope.py::test_the_world_rope_does_not_stretch_when_dragged)
ITERATIONS = 15
COLLIDE_EVERY = 2
CONTACT_KE = 1.0e5  # [N/m] rope-table and rope-rope contact stiffness
STRETCH_RIGIDITY = 1.0e4  # [N] EA of the cable
# [s] a segment lying on the table loses its spin about its own axis with this time constant:
# rolling resistance, which VBD's rigid capsules lack (ShapeConfig.mu_rolling is not read by it),
# so a released rope rolled on for seconds (benchmarks/drag_scene_bench.py)
ROLLING_TIME = 0.1
# Newton's VBD cable realises a joint bend stiffness EI / seg as about EI * seg^2 / VBD_BEND_GAIN_M2
# (benchmarks/bend_parity_bench.py; at 5 iterations 1/209, 1/822, 1/8500 of it at 24.2, 12.1,
# 3.77 mm segments, linear in EI, gain 0.1215 m^2), so the "calibrated" world multiplies its joint
# stiffnesses by VBD_BEND_GAIN_M2 / seg^2 to realise its parameters; twist is assumed to follow
# (same kernel term). At 15 iterations and 6.06 mm segments the gain is 0.0607 m^2 and no longer
# linear: a set 3e-5 / 1e-4 / 2.5e-4 / 1e-3 N m^2 is realised 0.55 / 0.97 / 1.01 / 5.4x, so the
# calibration holds in rope_a's range only (stiffer ropes bend several times too little).
VBD_BEND_GAIN_M2 = 0.0607
BENDING_MODES = ("solver", "calibrated")
PAD_HALF_WIDTH = 0.0135  # [m] half the finger pad width along the gripper's y axis
MAX_HELD = 8  # segments one gripper can hold at most (the pad width at ~0.75 r segments)
# A grip is friction-limited: where the grips hold the rope between them further apart than it
# is long (by more than SLIP_STRETCH), or the rope between is stretched by more than
# SPAN_SLIP_STRETCH (pulled taut around something), both held runs slide outward along the rope.
# The second is loose because VBD's iteration-limited cable reads 2-3 % long between two grips
# merely dragging it straight across the table (a pull a real grip holds): at 0.5 % the grips slid
# on that and let 27-39 mm too much rope through in a pull apart (benchmarks/world_slip_bench.py).
SLIP_STRETCH = 0.005
SPAN_SLIP_STRETCH = 0.05
MAX_SLIP = 4  # segments a grip slides per frame at most
PARKED = np.array([[-0.6, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0], [0.6, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0]])
# how far the hidden parameters are drawn from the catalogue ones (factor ranges)
STIFFNESS_RANGE = (0.3, 3.0)  # log-uniform
DAMPING_RANGE = (0.5, 2.0)  # log-uniform
FRICTION_RANGE = (0.5, 1.5)
MASS_RANGE = (0.8, 1.2)


@dataclass(frozen=True)
class WorldRopeParams:
    """The world rope's true physics: catalogue geometry, its own stiffness, damping, friction
    and mass, and the segment count. Stored only in ground_truth/world_rope.json."""

    length: float
    radius: float
    colour: tuple[float, float, float]
    mass_per_m: float
    bend_stiffness: float  # EI [N m^2]
    twist_stiffness: float  # GJ [N m^2]
    damping: float  # [s]: joint damping = damping x joint stiffness, as in RopeParams
    friction: float
    segments: int
    model: str = "vbd"  # "vbd" (Newton's cable) | "twin" (core.sim's own model, for checks)
    factors: dict[str, float] | None = None  # true / catalogue value per drawn parameter
    seed: int | None = None
    # "solver": joint stiffness EI / seg as Newton documents it (the cable then bends ~1e-4 as
    # much as EI says); "calibrated": scaled so that it bends as EI says (`stiffness_gain`)
    bending: str = "solver"

    def stiffness_gain(self) -> float:
        """Factor on the cable's bend and twist joint stiffness (1 unless calibrated)."""
        if self.bending not in BENDING_MODES:
            raise ValueError(f"unknown world bending {self.bending!r}; expected {BENDING_MODES}")
        if self.bending == "solver" or self.model != "vbd":
            return 1.0
        return VBD_BEND_GAIN_M2 / (self.length / self.segments) ** 2

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["colour"] = list(self.colour)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> WorldRopeParams:
        kw = dict(d)
        kw["colour"] = tuple(kw["colour"])
        return cls(**kw)

    def as_rope_params(self, n_particles: int = 100) -> RopeParams:
        """The same physics as core.sim RopeParams (what a perfect catalogue would say)."""
        return RopeParams(
            length=self.length,
            radius=self.radius,
            mass_per_m=self.mass_per_m,
            bend_stiffness=self.bend_stiffness,
            twist_stiffness=self.twist_stiffness,
            damping=self.damping,
            friction=self.friction,
            n_particles=int(n_particles),
            colour=self.colour,
        )


def twin_segments(nominal: RopeParams) -> int:
    """The twin's capsule count for this rope (core.sim's default: about 3 radii each)."""
    from core.sim.model import default_segments

    return default_segments(nominal.n_particles, nominal)


def world_segments(nominal: RopeParams) -> int:
    """The VBD world's segment count: SEGMENT_FACTOR times the twin's capsules (132 for the
    catalogue ropes; until 2026-12-25 it was 4 per three radii, 200-244, whose stretch VBD did
    not converge in the iterations it had)."""
    return SEGMENT_FACTOR * twin_segments(nominal)


def world_params_equal(
    nominal: RopeParams, model: str = "vbd", bending: str = "solver"
) -> WorldRopeParams:
    """A world with exactly the catalogue parameters (`model` "twin": also the twin's model;
    `bending`: see WorldRopeParams)."""
    segs = twin_segments(nominal) if model == "twin" else world_segments(nominal)
    factors = dict.fromkeys(("bend", "twist", "damping", "friction", "mass"), 1.0)
    return WorldRopeParams(
        nominal.length,
        nominal.radius,
        tuple(nominal.colour),
        nominal.mass_per_m,
        nominal.bend_stiffness,
        nominal.twist_stiffness,
        nominal.damping,
        nominal.friction,
        segs,
        model,
        factors,
        bending=bending,
    )


def draw_world_params(
    nominal: RopeParams, rng: np.random.Generator, bending: str = "solver"
) -> WorldRopeParams:
    """Hidden true parameters around the catalogue: stiffness x0.3-3, friction +-50 %, mass
    +-20 %, damping x0.5-2 (bend and twist drawn apart); radius and length are the rope's."""

    def loguniform(lo: float, hi: float) -> float:
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))

    f = {
        "bend": loguniform(*STIFFNESS_RANGE),
        "twist": loguniform(*STIFFNESS_RANGE),
        "damping": loguniform(*DAMPING_RANGE),
        "friction": float(rng.uniform(*FRICTION_RANGE)),
        "mass": float(rng.uniform(*MASS_RANGE)),
    }
    base = world_params_equal(nominal)
    return WorldRopeParams(
        base.length,
        base.radius,
        base.colour,
        nominal.mass_per_m * f["mass"],
        nominal.bend_stiffness * f["bend"],
        nominal.twist_stiffness * f["twist"],
        nominal.damping * f["damping"],
        nominal.friction * f["friction"],
        base.segments,
        "vbd",
        {k: round(v, 6) for k, v in f.items()},
        bending=bending,
    )


# ----------------------------------------------------------------------------- geometry


def rest_nodes(points: np.ndarray, n_seg: int, length: float, radius: float) -> np.ndarray:
    """`n_seg + 1` nodes at rest spacing along a polyline (centred), lifted off the table."""
    from core.sim.geometry import resample_to_rest, separate_crossings

    pts = resample_to_rest(np.asarray(points, dtype=np.float64), n_seg + 1, length)
    pts[:, 2] = np.maximum(pts[:, 2], radius + 2e-4)
    return separate_crossings(pts, radius)


def nodes_from_bodies(body_q: np.ndarray, half: float) -> np.ndarray:
    """Cable nodes (S+1, 3) from capsule poses (S, 7): segment ends, averaged at the joints."""
    from core.sim import quat as Q

    q = np.asarray(body_q, dtype=np.float64)
    axis = Q.rotate(q[:, 3:7], np.array([0.0, 0.0, 1.0]))
    a = q[:, :3] - half * axis
    b = q[:, :3] + half * axis
    return np.concatenate([a[:1], 0.5 * (b[:-1] + a[1:]), b[-1:]])


# ------------------------------------------------------------------------------- kernels


@functools.cache
def _pose_kernel():
    import warp as wp

    @wp.kernel
    def set_poses(
        pose_a: wp.array(dtype=wp.transform),
        pose_b: wp.array(dtype=wp.transform),
        alpha: float,
        inv_frame_dt: float,
        body_ids: wp.array(dtype=int),
        body_q: wp.array(dtype=wp.transform),
        body_qd: wp.array(dtype=wp.spatial_vector),
    ):
        # kinematic grippers move from pose_a to pose_b over the frame (linear + slerp)
        tid = wp.tid()
        pa = wp.transform_get_translation(pose_a[tid])
        pb = wp.transform_get_translation(pose_b[tid])
        qa = wp.transform_get_rotation(pose_a[tid])
        qb = wp.transform_get_rotation(pose_b[tid])
        body = body_ids[tid]
        body_q[body] = wp.transform(pa + (pb - pa) * alpha, wp.quat_slerp(qa, qb, alpha))
        body_qd[body] = wp.spatial_vector((pb - pa) * inv_frame_dt, wp.vec3(0.0))

    return set_poses


# ------------------------------------------------------------------------------ the sim


class WorldRope:
    """One VBD cable on the table with two kinematic grippers (the synthetic world).

    Mirrors core.sim.RopeSim's stepping: `set_grippers` places both grippers, `step` moves them
    from the last command to the next over one 30 Hz frame; an opening gripper lets go before
    the motion, a closing one grasps after it.
    """

    def __init__(
        self,
        points: np.ndarray,
        params: WorldRopeParams,
        device: str = "cpu",
        substeps: int = SUBSTEPS,
        iterations: int = ITERATIONS,
        use_graph: bool = True,
        collide_every: int = COLLIDE_EVERY,
    ) -> None:
        import warp as wp

        if params.model != "vbd":
            raise ValueError(f"WorldRope simulates the 'vbd' model, not {params.model!r}")
        self.params = params
        self.n_seg = int(params.segments)
        self.seg = params.length / self.n_seg
        self.substeps = int(substeps)
        self.iterations = int(iterations)
        self.collide_every = max(1, int(collide_every))
        self.device = wp.get_device(device)
        self.start = rest_nodes(points, self.n_seg, params.length, params.radius)
        self._build()
        self._cmd = np.concatenate([PARKED, np.ones((2, 1))], axis=1)  # (2, 8)
        self._closed = np.zeros(2, dtype=bool)
        self._held: list[list[int]] = [[], []]
        self._targets(self._cmd, self._cmd)
        self._teleport(self._cmd)
        self.graph = None
        if use_graph:
            self._frame()  # warm-up (compile, allocations) before capture
            with wp.ScopedCapture(device=self.device) as cap:
                self._frame()
            self.graph = cap.graph
        self.reset(self.start)  # undo the warm-up frames: a fresh rope starts like a reset one

    def _build(self) -> None:
        import newton
        import warp as wp

        p = self.params
        gain = p.stiffness_gain()
        b = newton.ModelBuilder()
        gap = max(0.002, 0.5 * p.radius)
        b.rigid_gap = gap
        volume = math.pi * p.radius**2 * self.seg + 4.0 / 3.0 * math.pi * p.radius**3
        cfg = newton.ModelBuilder.ShapeConfig(
            density=p.mass_per_m * self.seg / volume, mu=p.friction, gap=gap, ke=CONTACT_KE, kd=0.0
        )
        rest = np.zeros((self.n_seg + 1, 3))
        rest[:, 0] = np.arange(self.n_seg + 1) * self.seg
        rod = newton.Rod(
            self.start.astype(np.float32),
            rest_points=rest.astype(np.float32),
            radius=p.radius,
            stretch_rigidity=STRETCH_RIGIDITY,
            shear_rigidity=STRETCH_RIGIDITY,
            bend_rigidity=p.bend_stiffness * gain,
            twist_rigidity=p.twist_stiffness * gain,
        )
        bodies, _ = b.add_rod(
            rod=rod,
            cfg=cfg,
            bend_damping=p.damping * p.bend_stiffness * gain / self.seg,
            twist_damping=p.damping * p.twist_stiffness * gain / self.seg,
            label="world_rope",
        )
        self.rope_bodies = list(bodies)
        shapes = [b.body_shapes[i][0] for i in bodies]
        reach = max(2, int(math.ceil(2.0 * p.radius / self.seg + 1.0)))
        for i in range(self.n_seg):  # capsules closer along the rope than a diameter overlap
            for k in range(2, reach + 1):
                if i + k < self.n_seg:
                    b.add_shape_collision_filter_pair(shapes[i], shapes[i + k])
        self.grippers = [
            b.add_body(
                xform=wp.transform(wp.vec3(*PARKED[g, :3]), wp.quat(*PARKED[g, 3:7])),
                mass=0.0,
                is_kinematic=True,
                label=f"gripper{g}",
            )
            for g in range(2)
        ]
        # one disabled ball joint per (gripper, segment): a grasp enables the held ones
        self.grip_joints = np.array(
            [[b.add_joint_ball(g, s, enabled=False) for s in bodies] for g in self.grippers]
        )
        b.add_ground_plane(cfg=newton.ModelBuilder.ShapeConfig(mu=p.friction, ke=CONTACT_KE))
        b.color()
        self.model = b.finalize(device=self.device)
        self.pipeline = newton.CollisionPipeline(
            self.model, contact_matching="sticky", rigid_contact_max=12 * self.n_seg + 64
        )
        self.contacts = self.pipeline.contacts()
        self.solver = newton.solvers.SolverVBD(
            self.model, iterations=self.iterations, rigid_contact_history=True
        )
        self.state_0, self.state_1 = self.model.state(), self.model.state()
        self.control = self.model.control()
        self._enabled = self.model.joint_enabled.numpy().copy()
        self._X_p = self.model.joint_X_p.numpy().copy()
        self._X_c = self.model.joint_X_c.numpy().copy()
        self._rope_ids = wp.array(
            np.array(self.rope_bodies, dtype=np.int32), dtype=int, device=self.device
        )
        self._z_touch = wp.full(
            len(self.rope_bodies), float(p.radius + gap), dtype=float, device=self.device
        )
        self._ids = wp.array(np.array(self.grippers, dtype=np.int32), dtype=int, device=self.device)
        self._pose_a = wp.zeros(2, dtype=wp.transform, device=self.device)
        self._pose_b = wp.zeros(2, dtype=wp.transform, device=self.device)

    def reset(self, points: np.ndarray) -> None:
        """Start again from a new rope layout without rebuilding (building costs seconds): the
        capsules are posed along `points`, at rest, grippers parked and open, the solver's
        history cleared (its contact warm start aside: a reset rope settles within about
        0.5 mm of a fresh one)."""
        from core.sim.geometry import segment_frames

        self.start = rest_nodes(points, self.n_seg, self.params.length, self.params.radius)
        centres, quats = segment_frames(self.start)
        for state in (self.state_0, self.state_1):
            q = state.body_q.numpy()
            q[self.rope_bodies, :3], q[self.rope_bodies, 3:7] = centres, quats
            state.body_q.assign(q)
            state.body_qd.zero_()
        self._enabled[self.grip_joints.ravel()] = False
        self._closed[:] = False
        self._held = [[], []]
        self._push()
        self._cmd = np.concatenate([PARKED, np.ones((2, 1))], axis=1)
        self._targets(self._cmd, self._cmd)
        self._teleport(self._cmd)
        self.solver.reset(self.state_0, flags=0)

    # -- stepping ---------------------------------------------------------------------------

    def _frame(self) -> None:
        import warp as wp

        kernel, rolling = _pose_kernel(), rolling_kernel()
        dt = 1.0 / FPS / self.substeps
        for k in range(self.substeps):
            wp.launch(
                kernel,
                dim=2,
                inputs=[
                    self._pose_a,
                    self._pose_b,
                    (k + 1) / self.substeps,
                    FPS,
                    self._ids,
                    self.state_0.body_q,
                    self.state_0.body_qd,
                ],
                device=self.device,
            )
            self.state_0.clear_forces()
            if k % self.collide_every == 0:
                self.pipeline.collide(self.state_0, self.contacts)
            self.solver.step(self.state_0, self.state_1, self.control, self.contacts, dt)
            self.state_0, self.state_1 = self.state_1, self.state_0
            wp.launch(
                rolling,
                dim=self.n_seg,
                inputs=[self._rope_ids, self._z_touch, math.exp(-dt / ROLLING_TIME)],
                outputs=[self.state_0.body_q, self.state_0.body_qd],
                device=self.device,
            )

    def _run(self) -> None:
        import warp as wp

        if self.graph is not None:
            wp.capture_launch(self.graph)
        else:
            self._frame()

    def _targets(self, start: np.ndarray, end: np.ndarray) -> None:
        self._pose_a.assign(start[:, :7].astype(np.float32))
        self._pose_b.assign(end[:, :7].astype(np.float32))

    def _teleport(self, cmd: np.ndarray) -> None:
        for state in (self.state_0, self.state_1):
            q = state.body_q.numpy()
            q[self.grippers] = cmd[:, :7]
            state.body_q.assign(q)

    def set_grippers(self, poses16: np.ndarray) -> None:
        """Put both grippers at `poses16` (16,) at once, then apply its grasp commands."""
        cmd = np.asarray(poses16, dtype=np.float64).reshape(2, 8).copy()
        self._releases(cmd[:, 7])
        self._cmd = cmd
        self._targets(cmd, cmd)
        self._teleport(cmd)
        self._grasps(cmd[:, 7])

    def step(self, poses16: np.ndarray) -> None:
        """Advance one 30 Hz frame with the grippers moving to `poses16` (16,)."""
        cmd = np.asarray(poses16, dtype=np.float64).reshape(2, 8).copy()
        self._releases(cmd[:, 7])
        self._slip()
        self._targets(self._cmd, cmd)
        self._run()
        self._cmd = cmd
        self._grasps(cmd[:, 7])

    def settle(self, seconds: float) -> np.ndarray:
        """Let the rope rest with the grippers held still; returns the nodes."""
        self._targets(self._cmd, self._cmd)
        for _ in range(int(round(seconds * FPS))):
            self._run()
        return self.nodes()

    # -- grasping ---------------------------------------------------------------------------

    def _releases(self, openness: np.ndarray) -> None:
        opening = self._closed & ~is_closed(openness, self._closed)
        for g in np.flatnonzero(opening):
            self._closed[g] = False
            self._enabled[self.grip_joints[g]] = False
            self._held[g] = []
        if opening.any():
            self._push()

    def _grasps(self, openness: np.ndarray) -> None:
        closing = ~self._closed & is_closed(openness, self._closed)
        if not closing.any():
            return
        q = self.state_0.body_q.numpy().astype(np.float64)
        for g in np.flatnonzero(closing):
            self._closed[g] = True
            self._held[g] = self._pick(g, q)
            self._hold(g, self._held[g], q)
        self._push()

    def _pick(self, g: int, q: np.ndarray) -> list[int]:
        """Segments between the finger pads: a contiguous run around the nearest segment, each
        within the capture radius of the TCP and the pad width along the gripper's y axis."""
        from core.sim import quat as Q

        caps = q[self.rope_bodies]
        axis = Q.rotate(caps[:, 3:7], np.array([0.0, 0.0, 1.0]))
        h = 0.5 * self.seg
        tcp = self._cmd[g, :3]
        dist = segment_point_distance(caps[:, :3] - h * axis, caps[:, :3] + h * axis, tcp)
        other = set(self._held[1 - g])
        dist[list(other)] = np.inf
        i0 = int(np.argmin(dist))
        if dist[i0] > DEFAULT_CAPTURE_RADIUS:
            return []
        y_axis = Q.rotate(self._cmd[g, 3:7], np.array([0.0, 1.0, 0.0]))
        lateral = np.abs((caps[:, :3] - tcp) @ y_axis)
        ok = (dist <= DEFAULT_CAPTURE_RADIUS) & (lateral <= PAD_HALF_WIDTH)
        ok[i0] = True
        held = [i0]
        for step in (-1, 1):
            i = i0 + step
            while 0 <= i < self.n_seg and ok[i] and len(held) < MAX_HELD:
                held.append(i)
                i += step
        return sorted(held)

    def _hold(self, g: int, segments: list[int], q: np.ndarray) -> None:
        from core.sim import quat as Q

        grip = self._cmd[g, :7]
        inv = Q.conjugate(grip[3:7])
        for s in segments:
            j = self.grip_joints[g, s]
            cap = q[self.rope_bodies[s]]
            self._X_p[j] = (*Q.rotate(inv, cap[:3] - grip[:3]), 0.0, 0.0, 0.0, 1.0)
            self._X_c[j] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
            self._enabled[j] = True

    def _slip(self) -> None:
        """Both grips pulling a rope taut between them: each slides outward along the rope by
        half the excess (its held run moves that many segments outward, in the same places)."""
        if not all(self._held):
            return
        lo = 0 if min(self._held[0]) < min(self._held[1]) else 1
        a, b = max(self._held[lo]), min(self._held[1 - lo])  # inner held segments
        if b - a < 2:
            return
        nodes = self.nodes()
        span = np.linalg.norm(np.diff(nodes[a + 1 : b + 1], axis=0), axis=1).sum()
        excess = max(
            span - (b - a - 1) * self.seg * (1.0 + SPAN_SLIP_STRETCH),
            # where the grips want the inner held segments: a rope that does not stretch would
            # otherwise be held by ball joints pulled centimetres apart (VBD gives way there)
            self._held_chord(lo, a, 1 - lo, b) - (b - a) * self.seg * (1.0 + SLIP_STRETCH),
        )
        if excess <= 0.0:
            return
        steps = min(MAX_SLIP, int(np.ceil(0.5 * excess / self.seg)))
        for g, inward in ((lo, 1), (1 - lo, -1)):
            held = sorted(self._held[g])
            after = [s - inward * steps for s in held if 0 <= s - inward * steps < self.n_seg]
            # the rope slides through the fingers: the segments held now take the places in the
            # grip of those held before (inner side first), wherever they lie at the moment
            places = self._X_p[self.grip_joints[g, held]].copy()
            n = len(after)  # fewer where the run reaches the rope's end (0: it slid out)
            places = places[len(held) - n :] if inward > 0 else places[:n]
            self._enabled[self.grip_joints[g, held]] = False
            self._X_p[self.grip_joints[g, after]] = places
            self._enabled[self.grip_joints[g, after]] = True
            self._held[g] = after
        self._push()

    def _held_chord(self, g0: int, s0: int, g1: int, s1: int) -> float:
        """Distance between where gripper g0 holds segment s0 and gripper g1 segment s1 [m]."""
        from core.sim import quat as Q

        def anchor(g: int, s: int) -> np.ndarray:
            grip = self._cmd[g, :7]
            return grip[:3] + Q.rotate(grip[3:7], self._X_p[self.grip_joints[g, s], :3])

        return float(np.linalg.norm(anchor(g0, s0) - anchor(g1, s1)))

    def _push(self) -> None:
        import newton

        self.model.joint_X_p.assign(self._X_p.astype(np.float32))
        self.model.joint_X_c.assign(self._X_c.astype(np.float32))
        self.model.joint_enabled.assign(self._enabled)
        self.solver.notify_model_changed(newton.ModelFlags.JOINT_PROPERTIES)

    # -- read-out ---------------------------------------------------------------------------

    def nodes(self) -> np.ndarray:
        """(S+1, 3) cable nodes, ordered end to end."""
        q = self.state_0.body_q.numpy()[self.rope_bodies]
        return nodes_from_bodies(q, 0.5 * self.seg)

    def grasped(self) -> np.ndarray:
        """(2,) whether each gripper holds rope."""
        return np.array([bool(h) for h in self._held])

    def commands(self) -> np.ndarray:
        """(2, 8) the last gripper command."""
        return self._cmd.copy()


def world_playback(
    nodes0: np.ndarray,
    poses30: np.ndarray,
    params: WorldRopeParams,
    settle_seconds: float = 0.2,
    device: str = "cpu",
    substeps: int = SUBSTEPS,
    iterations: int = ITERATIONS,
    collide_every: int = COLLIDE_EVERY,
    sim: WorldRope | None = None,
):
    """Play the 30 Hz teleoperation (T, 16) on the world rope; a core.sim PlaybackResult.

    The same sequence as core.sim's playback: grippers at frame 0 but open, the rope settles,
    frame 0's grasp commands apply, then one step per frame. `sim`: an existing rope of
    these parameters to reset and reuse (building one takes seconds).
    """
    from core.sim.playback import PlaybackResult
    from core.sim.validation import validate_poses

    poses = validate_poses(np.asarray(poses30, dtype=np.float64), "poses30")
    if sim is None:
        sim = WorldRope(nodes0, params, device, substeps, iterations, collide_every=collide_every)
    else:
        sim.reset(nodes0)
    T = len(poses)
    out_p = np.empty((T, params.segments + 1, 3), dtype=np.float32)
    out_g = np.empty((T, 2, 7), dtype=np.float32)
    out_o = np.empty((T, 2), dtype=np.float32)
    out_k = np.empty((T, 2), dtype=bool)

    def record(t: int) -> None:
        out_p[t] = sim.nodes()
        if not np.isfinite(out_p[t]).all():
            raise RuntimeError(f"world rope diverged at frame {t}")
        cmd = sim.commands()
        out_g[t], out_o[t], out_k[t] = cmd[:, :7], cmd[:, 7], sim.grasped()

    first_open = poses[0].copy()
    first_open[[7, 15]] = 1.0
    sim.set_grippers(first_open)
    if settle_seconds > 0:
        sim.settle(settle_seconds)
    sim.set_grippers(poses[0])
    record(0)
    for t in range(1, T):
        sim.step(poses[t])
        record(t)
    return PlaybackResult(particles=out_p, gripper_poses=out_g, openness=out_o, grasped=out_k)
