"""Newton XPBD rope twin: capsule links joined by D6 joints, self-contact, table, two grippers.

Each of the N - 1 segments is a rigid capsule (position + orientation, Cosserat-style); the
D6 joints between neighbours lock the three linear axes (near-inextensible) and hold bend
(x, y) and twist (z) with angular springs. Rope-rope contact uses a small contact gap and
skips neighbouring capsule pairs (i, i+1), (i, i+2) that touch by construction. The two
grippers are kinematic bodies; a grasp enables a pre-built fixed joint to the nearest
segment(s) with the current relative pose. One frame (1/30 s) of substeps is captured into a
warp graph once (CPU or CUDA) and replayed.

`n_worlds > 1` (or a (W, N, 3) start array) builds one rope per Newton world for batch playback.
"""

from __future__ import annotations

import functools
import os
import threading
import warnings
from collections.abc import Sequence
from functools import cache

import numpy as np

from core.data.polyline import cumulative_arc_length
from core.data.rope_params import RopeParams
from core.sim import quat as Q
from core.sim.gripper import (
    DEFAULT_CAPTURE_RADIUS,
    SLIP_STRETCH,
    SLIP_TOLERANCE,
    GripperState,
    is_closed,
    pick_segments,
)

FPS = 30.0
DEFAULT_SUBSTEPS = 20
DEFAULT_ITERATIONS = 2
DEFAULT_COLLIDE_EVERY = 2
CONTACT_SKIN = 0.05  # contact skin per capsule, fraction of the radius (absorbs solver slop)
DEFAULT_CHAIN_SWEEPS = 2
GRASP_JOINTS_PER_GRIPPER = 2
SLIP_MAX_SEGMENTS = 1.5  # a grip slides at most this many segments before it moves on
SLIP_MAX_HANDOVERS = 6  # segments a grip may let go of in one frame
PARKED_POSES = np.array(
    [[-0.6, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 1.0], [0.6, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 1.0]]
)


# ----------------------------------------------------------------------------- input checks


def validate_particles(particles: np.ndarray, what: str = "particles") -> np.ndarray:
    """(N, 3) finite float64 array with N >= 3, else a ValueError that says what is wrong."""
    arr = np.asarray(particles, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{what} must have shape (N, 3), got {arr.shape}")
    if arr.shape[0] < 3:
        raise ValueError(f"{what} needs at least 3 particles, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.isfinite(arr).all(axis=1))[0, 0])
        raise ValueError(f"{what} contains non-finite values (first at particle {bad})")
    return arr


def validate_poses(poses: np.ndarray, what: str = "poses") -> np.ndarray:
    """(..., 16) finite array; quaternions normalised (with a warning when they were not)."""
    arr = np.array(poses, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 16:
        raise ValueError(
            f"{what} must be 16 values per frame ([x,y,z,qx,qy,qz,qw,open] x 2 arms), "
            f"got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} contains non-finite values")
    for arm in range(2):
        q = arr[..., arm * 8 + 3 : arm * 8 + 7]
        norm = np.linalg.norm(q, axis=-1)
        if np.any(norm < 1e-9):
            raise ValueError(f"{what}: arm {arm} has a zero quaternion")
        if np.any(np.abs(norm - 1.0) > 1e-3):
            warnings.warn(
                f"{what}: arm {arm} quaternions are not unit length "
                f"(norm {norm.min():.4f}..{norm.max():.4f}); normalising",
                stacklevel=3,
            )
        arr[..., arm * 8 + 3 : arm * 8 + 7] = q / norm[..., None]
    arr[..., 7] = np.clip(arr[..., 7], 0.0, 1.0)
    arr[..., 15] = np.clip(arr[..., 15], 0.0, 1.0)
    return arr


# ----------------------------------------------------------------------- initial geometry


def resample_to_rest(points: np.ndarray, n: int, length: float) -> np.ndarray:
    """n points at rest spacing length/(n-1) along the polyline, centred on it.

    A polyline longer than the rope is trimmed equally at both ends, a shorter one is extended
    along its end tangents, so the rope keeps its rest length whatever perception measured.
    """
    pts = validate_particles(points)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
    pts = pts[keep]
    if len(pts) < 2:
        raise ValueError("particles collapse to a single point")
    seglen = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = cumulative_arc_length(pts)
    total = s[-1]
    targets = (total - length) / 2.0 + np.arange(n) * (length / (n - 1))
    out = np.empty((n, 3))
    for k in range(3):
        out[:, k] = np.interp(targets, s, pts[:, k])
    t0 = (pts[1] - pts[0]) / seglen[0]
    t1 = (pts[-1] - pts[-2]) / seglen[-1]
    lo = targets < 0
    hi = targets > total
    out[lo] = pts[0] + targets[lo, None] * t0
    out[hi] = pts[-1] + (targets[hi, None] - total) * t1
    return out


def _segment_distances(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All-pairs closest distances between segments a[i]->b[i]; returns (dist, s, t)."""
    d1 = (b - a)[:, None, :]
    d2 = (b - a)[None, :, :]
    r = a[:, None, :] - a[None, :, :]
    aa = np.sum(d1 * d1, -1)
    ee = np.sum(d2 * d2, -1)
    f = np.sum(d2 * r, -1)
    c = np.sum(d1 * r, -1)
    bb = np.sum(d1 * d2, -1)
    denom = aa * ee - bb * bb
    s = np.where(denom > 1e-18, np.clip((bb * f - c * ee) / np.maximum(denom, 1e-18), 0, 1), 0.0)
    t = np.clip((bb * s + f) / np.maximum(ee, 1e-18), 0, 1)
    s = np.clip((bb * t - c) / np.maximum(aa, 1e-18), 0, 1)
    p1 = a[:, None, :] + s[..., None] * d1
    p2 = a[None, :, :] + t[..., None] * d2
    return np.linalg.norm(p1 - p2, axis=-1), s, t


def min_self_distance(points: np.ndarray, radius: float, seg: float | None = None) -> float:
    """Smallest centreline distance between segments that are not neighbours along the rope.

    Pairs closer along the rope than pi * radius (plus two segments) are skipped: a rope cannot
    reach those without folding tighter than its own thickness.
    """
    pts = np.asarray(points, dtype=np.float64)
    return min_segment_distance(pts[:-1], pts[1:], radius, seg)


def min_segment_distance(
    seg_a: np.ndarray, seg_b: np.ndarray, radius: float, seg: float | None = None
) -> float:
    """`min_self_distance` for segments given by their end points a[i] -> b[i] (M, 3) each."""
    seg_a = np.asarray(seg_a, dtype=np.float64)
    seg_b = np.asarray(seg_b, dtype=np.float64)
    if seg is None:
        seg = float(np.mean(np.linalg.norm(seg_b - seg_a, axis=1)))
    d, _, _ = _segment_distances(seg_a, seg_b)
    m = len(seg_a)
    skip = int(np.ceil(np.pi * radius / seg)) + 2
    i, j = np.triu_indices(m, k=skip)
    if len(i) == 0:
        return float("inf")
    return float(d[i, j].min())


def crossings(points: np.ndarray) -> list[tuple[int, int, bool]]:
    """Crossings of the rope seen from above: (segment i, segment j > i, i is on top).

    Used to check that settling keeps the topology (same crossings, same strand on top).
    """
    p = np.asarray(points, dtype=np.float64)
    a, b = p[:-1, :2], p[1:, :2]
    d = b - a
    m = len(a)
    i, j = np.triu_indices(m, k=2)
    den = d[i, 0] * d[j, 1] - d[i, 1] * d[j, 0]
    ok = np.abs(den) > 1e-15
    w = a[j] - a[i]
    s = np.where(ok, (w[:, 0] * d[j, 1] - w[:, 1] * d[j, 0]) / np.where(ok, den, 1), -1)
    t = np.where(ok, (w[:, 0] * d[i, 1] - w[:, 1] * d[i, 0]) / np.where(ok, den, 1), -1)
    hit = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    out = []
    for k in np.flatnonzero(hit):
        zi = p[i[k], 2] + s[k] * (p[i[k] + 1, 2] - p[i[k], 2])
        zj = p[j[k], 2] + t[k] * (p[j[k] + 1, 2] - p[j[k], 2])
        out.append((int(i[k]), int(j[k]), bool(zi > zj)))
    return out


def separate_crossings(points: np.ndarray, radius: float, iterations: int = 30) -> np.ndarray:
    """Lift the upper strand at each crossing until strands are >= 2.1 radii apart.

    Which strand is on top comes from the z of the closest points, so the topology given by
    perception (over/under) is kept; the lift is spread smoothly along the upper strand.
    """
    pts = np.array(points, dtype=np.float64)
    n = len(pts)
    seg = float(np.mean(np.linalg.norm(np.diff(pts, axis=0), axis=1)))
    skip = int(np.ceil(np.pi * radius / seg)) + 2
    want = 2.1 * radius
    idx = np.arange(n)
    width = max(3.0 * radius / seg, 1.5)
    for _ in range(iterations):
        d, s, t = _segment_distances(pts[:-1], pts[1:])
        m = n - 1
        i, j = np.triu_indices(m, k=skip)
        close = d[i, j] < want
        if not np.any(close):
            break
        lift = np.zeros(n)
        for a, b in zip(i[close], j[close], strict=True):
            za = pts[a, 2] + s[a, b] * (pts[a + 1, 2] - pts[a, 2])
            zb = pts[b, 2] + t[a, b] * (pts[b + 1, 2] - pts[b, 2])
            top, u = (a, s[a, b]) if za >= zb else (b, t[a, b])
            deficit = want - d[a, b] + 1e-4
            centre = top + u
            lift = np.maximum(lift, deficit * np.exp(-0.5 * ((idx - centre) / width) ** 2))
        pts[:, 2] += lift
    return pts


def default_segments(n_points: int, params: RopeParams) -> int:
    """Capsule count: about three radii per capsule (at most one per particle interval)."""
    return int(min(n_points - 1, max(8, round(params.length / (3.0 * params.radius)))))


def prepare_initial(points: np.ndarray, params: RopeParams, n: int | None = None) -> np.ndarray:
    """Perceived points -> simulation start: rest spacing, above the table, crossings apart."""
    pts = validate_particles(points)
    n = len(pts) if n is None else n
    pts = resample_to_rest(pts, n, params.length)
    pts[:, 2] = np.maximum(pts[:, 2], params.radius + 2e-4)
    return separate_crossings(pts, params.radius)


def segment_frames(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Capsule centres (M,3) and twist-free orientations (M,4 xyzw, local z along the segment)."""
    d = np.diff(points, axis=0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    quats = np.empty((len(d), 4))
    quats[0] = Q.from_two_vectors(np.array([0.0, 0.0, 1.0]), d[0])
    for i in range(1, len(d)):  # parallel transport: minimal rotation from segment to segment
        quats[i] = Q.normalize(Q.multiply(Q.from_two_vectors(d[i - 1], d[i]), quats[i - 1]))
    return 0.5 * (points[:-1] + points[1:]), quats


def _rotate1(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """One vector rotated by one xyzw quaternion (plain floats: called per frame per grip)."""
    x, y, z, w = (float(c) for c in q)
    vx, vy, vz = (float(c) for c in v)
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return np.array(
        [
            vx + w * tx + (y * tz - z * ty),
            vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx),
        ]
    )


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


# ----------------------------------------------------------------------------- warp kernels


@cache
def _kernels():
    import warp as wp

    # Per-module "load took N ms" lines drown the CLI's output; ROPETWIN_WARP_VERBOSE=1 keeps them.
    if not os.environ.get("ROPETWIN_WARP_VERBOSE"):
        wp.config.quiet = True

    @wp.kernel
    def set_gripper_poses(
        pose_a: wp.array(dtype=wp.transform),
        pose_b: wp.array(dtype=wp.transform),
        alpha: float,
        inv_frame_dt: float,
        body_ids: wp.array(dtype=int),
        body_q: wp.array(dtype=wp.transform),
        body_qd: wp.array(dtype=wp.spatial_vector),
    ):
        tid = wp.tid()
        a = pose_a[tid]
        b = pose_b[tid]
        pa = wp.transform_get_translation(a)
        pb = wp.transform_get_translation(b)
        q = wp.quat_slerp(wp.transform_get_rotation(a), wp.transform_get_rotation(b), alpha)
        p = pa + (pb - pa) * alpha
        body = body_ids[tid]
        body_q[body] = wp.transform(p, q)
        body_qd[body] = wp.spatial_vector((pb - pa) * inv_frame_dt, wp.vec3(0.0))

    @wp.kernel
    def rope_points(
        body_q: wp.array(dtype=wp.transform),
        seg: wp.array(dtype=float),
        n_points: int,
        n_seg: int,
        bodies_per_world: int,
        out: wp.array(dtype=wp.vec3),
    ):
        # point j sits at arc length j * L / (N - 1) on the capsule axes (uniform resampling)
        tid = wp.tid()
        w = tid // n_points
        j = tid - w * n_points
        sl = seg[w]
        arc = float(j) * sl * float(n_seg) / float(n_points - 1)
        i = wp.min(int(arc / sl), n_seg - 1)
        u = arc - (float(i) + 0.5) * sl
        out[tid] = wp.transform_point(body_q[w * bodies_per_world + i], wp.vec3(0.0, 0.0, u))

    @wp.kernel
    def chain_project(
        body_q: wp.array(dtype=wp.transform),
        body_qd: wp.array(dtype=wp.spatial_vector),
        inv_m: wp.array(dtype=float),
        inv_I: wp.array(dtype=wp.mat33),
        pinned: wp.array(dtype=int),
        seg: wp.array(dtype=float),
        n_seg: int,
        bodies_per_world: int,
        sweeps: int,
        inv_dt: float,
    ):
        # Gauss-Seidel sweeps (forward, backward) of the joint point constraints along the chain:
        # XPBD's parallel joint solve propagates tension slowly through a long light chain.
        w = wp.tid()
        base = w * bodies_per_world
        h = 0.5 * seg[w]
        for sweep in range(sweeps):
            for k in range(n_seg - 1):
                i = k
                if sweep % 2 == 1:
                    i = n_seg - 2 - k
                ia = base + i
                ib = ia + 1
                qa = body_q[ia]
                qb = body_q[ib]
                rota = wp.transform_get_rotation(qa)
                rotb = wp.transform_get_rotation(qb)
                xa = wp.transform_get_translation(qa)
                xb = wp.transform_get_translation(qb)
                ra = wp.quat_rotate(rota, wp.vec3(0.0, 0.0, h))
                rb = wp.quat_rotate(rotb, wp.vec3(0.0, 0.0, -h))
                d = (xb + rb) - (xa + ra)
                c = wp.length(d)
                if c > 1.0e-9:
                    n = d / c
                    wa = 0.0
                    wb = 0.0
                    Ra = wp.quat_to_matrix(rota)
                    Rb = wp.quat_to_matrix(rotb)
                    Ia = Ra * inv_I[ia] * wp.transpose(Ra)
                    Ib = Rb * inv_I[ib] * wp.transpose(Rb)
                    if pinned[ia] == 0:
                        rna = wp.cross(ra, n)
                        wa = inv_m[ia] + wp.dot(rna, Ia * rna)
                    if pinned[ib] == 0:
                        rnb = wp.cross(rb, n)
                        wb = inv_m[ib] + wp.dot(rnb, Ib * rnb)
                    if wa + wb > 0.0:
                        p = n * (c / (wa + wb))
                        if pinned[ia] == 0:
                            dxa = p * inv_m[ia]
                            dwa = Ia * wp.cross(ra, p)
                            qn = rota + 0.5 * wp.quat(dwa[0], dwa[1], dwa[2], 0.0) * rota
                            body_q[ia] = wp.transform(xa + dxa, wp.normalize(qn))
                            body_qd[ia] = body_qd[ia] + wp.spatial_vector(
                                dxa * inv_dt, dwa * inv_dt
                            )
                        if pinned[ib] == 0:
                            dxb = -p * inv_m[ib]
                            dwb = -(Ib * wp.cross(rb, p))
                            qn = rotb + 0.5 * wp.quat(dwb[0], dwb[1], dwb[2], 0.0) * rotb
                            body_q[ib] = wp.transform(xb + dxb, wp.normalize(qn))
                            body_qd[ib] = body_qd[ib] + wp.spatial_vector(
                                dxb * inv_dt, dwb * inv_dt
                            )

    @wp.kernel
    def slide_grasps(
        xp_a: wp.array(dtype=wp.transform),
        xp_b: wp.array(dtype=wp.transform),
        alpha: float,
        joint_ids: wp.array(dtype=int),
        joint_X_p: wp.array(dtype=wp.transform),
    ):
        # a slipping grasp: the held segment slides through the fingers smoothly over the frame
        tid = wp.tid()
        a = wp.transform_get_translation(xp_a[tid])
        b = wp.transform_get_translation(xp_b[tid])
        joint_X_p[joint_ids[tid]] = wp.transform(
            a + (b - a) * alpha, wp.transform_get_rotation(xp_b[tid])
        )

    return set_gripper_poses, rope_points, chain_project, slide_grasps


# ------------------------------------------------------------------------------- simulator


# Warp's CPU graph capture is process-wide: kernels launched by any thread while one RopeSim
# captures land in its graph ("Graph capture already in progress" or a corrupted graph). The
# inspector simulates several demos at once in threads, so every RopeSim entry point that
# launches kernels holds this lock.
_WARP_LOCK = threading.RLock()


def _serialized(fn):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with _WARP_LOCK:
            return fn(*args, **kwargs)

    return wrapper


class RopeSim:
    """One rope (or W ropes in parallel Newton worlds) with two kinematic grippers.

    particles0: (N, 3) ordered points (any N >= 3; `particles()` returns the same N), or
    (W, N, 3) one start per world. The rest length comes from `params.length`: the polyline is
    resampled to it (centred), lifted above the table and crossings are pulled apart keeping
    which strand is on top. `segments` capsules (default about 3 radii long) carry the physics.
    Per frame `step` moves the grippers from their last command to the new one (linear +
    slerp over the substeps); a gripper that opens releases before the motion, one that closes
    grasps after it (nearest segments within `capture_radius` of its TCP).
    """

    @_serialized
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
        chain_sweeps: int = DEFAULT_CHAIN_SWEEPS,
        broad_phase: str | None = None,
    ):
        import warp as wp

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
        if iterations < 2:
            raise ValueError("iterations must be >= 2 (1 lets this XPBD rope diverge)")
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
        self.chain_sweeps = int(chain_sweeps)
        self.substeps = substeps
        self.iterations = iterations
        self.capture_radius = capture_radius
        self.frame_dt = 1.0 / FPS
        self.device = wp.get_device(device)
        self.start_points = np.stack(
            [
                prepare_initial(validate_particles(s, f"particles0[{w}]"), p, self.n_seg + 1)
                for w, (s, p) in enumerate(zip(starts, plist, strict=True))
            ]
        )
        self._contact_gap = contact_gap
        self._solver_options = dict(solver_options or {})
        self._broad_phase = broad_phase
        self._build()
        self._gripper_cmd = np.repeat(PARKED_POSES[None], self.n_worlds, axis=0)
        self._closed = np.zeros((self.n_worlds, 2), dtype=bool)
        self._grasp_segments: list[list[list[int]]] = [[[], []] for _ in range(self.n_worlds)]
        self._slid = np.zeros((self.n_worlds, 2))  # rope slid through each grip since its grasp
        # per world: gripper distance up to which no grip can need to slide (inf: not both held)
        self._slip_free = np.full(self.n_worlds, np.inf)
        self._slip_dirty: set[int] = set()
        self._write_gripper_targets(self._gripper_cmd, self._gripper_cmd)
        self._teleport_grippers(self._gripper_cmd)
        self.graph = None
        if use_graph:
            self._capture()

    # -- construction -----------------------------------------------------------------------

    def _world_builder(self, pts: np.ndarray, p: RopeParams):
        import newton
        import warp as wp

        b = newton.ModelBuilder()
        seg = p.length / self.n_seg
        half = 0.5 * seg
        gap = self._contact_gap if self._contact_gap is not None else max(0.002, 0.5 * p.radius)
        b.rigid_gap = gap
        volume = np.pi * p.radius**2 * seg + 4.0 / 3.0 * np.pi * p.radius**3
        cfg = newton.ModelBuilder.ShapeConfig(
            density=p.mass_per_m * seg / volume,
            mu=p.friction,
            gap=gap,
            margin=CONTACT_SKIN * p.radius,
        )
        centres, quats = segment_frames(pts)
        bodies, shapes, joints = [], [], []
        kb = p.bend_stiffness / seg
        kt = p.twist_stiffness / seg
        for i in range(self.n_seg):
            body = b.add_link(
                xform=wp.transform(wp.vec3(*centres[i]), wp.quat(*quats[i])), label=f"seg{i}"
            )
            shapes.append(b.add_shape_capsule(body, radius=p.radius, half_height=half, cfg=cfg))
            if i == 0:
                joints.append(b.add_joint_free(child=body))
            else:
                ax = newton.ModelBuilder.JointDofConfig
                joints.append(
                    b.add_joint_d6(
                        bodies[-1],
                        body,
                        linear_axes=[],
                        angular_axes=[
                            ax(axis=(1, 0, 0), target_ke=kb, target_kd=kb * p.damping),
                            ax(axis=(0, 1, 0), target_ke=kb, target_kd=kb * p.damping),
                            ax(axis=(0, 0, 1), target_ke=kt, target_kd=kt * p.damping),
                        ],
                        parent_xform=wp.transform(wp.vec3(0.0, 0.0, half), wp.quat_identity()),
                        child_xform=wp.transform(wp.vec3(0.0, 0.0, -half), wp.quat_identity()),
                        collision_filter_parent=True,
                    )
                )
            bodies.append(body)
        b.add_articulation(joints)
        # capsules closer along the rope than their diameter touch by construction: filter them
        reach = max(2, int(np.ceil(2.0 * p.radius / seg + 1.0 + 1e-9)))
        for i in range(self.n_seg):
            for k in range(2, reach + 1):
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
        ground = newton.ModelBuilder.ShapeConfig(
            mu=float(np.mean([p.friction for p in self.params]))
        )
        main.add_ground_plane(cfg=ground)
        self.model = main.finalize(device=self.device)
        self.solver = newton.solvers.SolverXPBD(
            self.model, iterations=self.iterations, **self._solver_options
        )
        self.state_0 = self.model.state()
        self.state_1 = self.model.state()
        self.control = self.model.control()
        per_world = self.n_seg * 6 + 16
        self.pipeline = newton.CollisionPipeline(
            self.model, rigid_contact_max=per_world * self.n_worlds, broad_phase=self._broad_phase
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
        self._pose_a = wp.zeros(2 * self.n_worlds, dtype=wp.transform, device=self.device)
        self._pose_b = wp.zeros(2 * self.n_worlds, dtype=wp.transform, device=self.device)
        self._seg_wp = wp.array(2.0 * np.array(self._half, dtype=np.float32), device=self.device)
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

    # -- stepping ---------------------------------------------------------------------------

    def _simulate_frame(self) -> None:
        import warp as wp

        set_poses, _, project, slide = _kernels()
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
            self.state_0.clear_forces()
            if k % self.collide_every == 0:
                self.pipeline.collide(self.state_0, self.contacts)
            self.solver.step(self.state_0, self.state_1, self.control, self.contacts, dt)
            self.state_0, self.state_1 = self.state_1, self.state_0
            if self.chain_sweeps > 0:
                wp.launch(
                    project,
                    dim=self.n_worlds,
                    inputs=[
                        self.state_0.body_q,
                        self.state_0.body_qd,
                        self.model.body_inv_mass,
                        self.model.body_inv_inertia,
                        self._pinned_wp,
                        self._seg_wp,
                        self.n_seg,
                        self.bodies_per_world,
                        self.chain_sweeps,
                        1.0 / dt,
                    ],
                    device=self.device,
                )

    def _write_gripper_targets(self, start: np.ndarray, end: np.ndarray) -> None:
        a = np.concatenate([start[..., :3], start[..., 3:7]], axis=-1).reshape(-1, 7)
        b = np.concatenate([end[..., :3], end[..., 3:7]], axis=-1).reshape(-1, 7)
        self._pose_a.assign(a.astype(np.float32))
        self._pose_b.assign(b.astype(np.float32))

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

    @_serialized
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

    @_serialized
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

    @_serialized
    def settle(self, seconds: float = 1.0) -> np.ndarray:
        """Let the rope come to rest (gravity, table, self-contact) with the grippers held still.

        Returns the particles of world 0 (N, 3); `particles_all()` has every world.
        """
        frames = int(round(seconds * FPS))
        self._write_gripper_targets(self._gripper_cmd, self._gripper_cmd)
        for _ in range(frames):
            self._run_frame()
        return self.particles()

    # -- grasping ---------------------------------------------------------------------------

    def _releases(self, openness: np.ndarray) -> None:
        opening = self._closed & ~is_closed(openness, self._closed)  # all worlds at once
        if not opening.any():
            return
        for w, g in zip(*(i.tolist() for i in np.nonzero(opening)), strict=True):
            self._closed[w, g] = False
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
            axis = Q.rotate(caps[:, 3:7], np.array([0.0, 0.0, 1.0]))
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
        axis = _rotate1(xp[3:7], np.array([0.0, 0.0, inward]))
        local = xp[:3] + self._half[w] * axis
        return pose[:3] + _rotate1(pose[3:7], local), _rotate1(pose[3:7], axis)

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
        for w in self._slip_dirty:
            self._slip_free[w] = self._slip_free_distance(w)
        self._slip_dirty.clear()
        # exact pre-filter, all worlds at once: each inner rope end lies within its reach of the
        # gripper, so gripper targets closer than `_slip_free` leave nothing to slide
        apart = np.linalg.norm(cmd[:, 0, :3] - cmd[:, 1, :3], axis=1)
        seg_all = 2.0 * np.asarray(self._half)
        due = (self._slid >= seg_all[:, None] - 1e-9).any(axis=1)
        both = [
            w
            for w in np.flatnonzero((apart > self._slip_free) | due).tolist()
            if all(self._grasp_segments[w][g] for g in range(2))
        ]
        if not both:
            return False
        self._slip_dirty.update(both)
        cache: list[np.ndarray] = []

        def body_q() -> np.ndarray:  # read back only when a grip hands over
            if not cache:
                cache.append(self.state_0.body_q.numpy().astype(np.float64))
            return cache[0]

        old = self._joint_X_p[self._grasp_jids].copy()
        handed = np.zeros((self.n_worlds, 2), dtype=bool)
        slipping = False
        for w in both:
            seg = 2.0 * self._half[w]
            lo = 0 if min(self._grasp_segments[w][0]) < min(self._grasp_segments[w][1]) else 1
            inward = np.where(np.arange(2) == lo, 1.0, -1.0)  # +z of the segment points inward
            pose = [np.concatenate([cmd[w, g, :3], cmd[w, g, 3:7]]) for g in range(2)]
            for g in range(2):  # rope slid a full segment since the grasp: hold the next one out
                if self._slid[w, g] >= seg - 1e-9:
                    self._hand_over(w, g, inward[g], body_q())
                    handed[w, g] = True
            for _ in range(SLIP_MAX_HANDOVERS):
                if not all(self._grasp_segments[w][g] for g in range(2)):
                    break  # slid off the rope's end: that gripper holds nothing now
                apart = abs(max(self._grasp_segments[w][lo]) - min(self._grasp_segments[w][1 - lo]))
                allowed = (apart - 1) * seg * (1.0 + SLIP_STRETCH)  # the free segments between
                allowed += SLIP_TOLERANCE * self.params[w].radius
                ends, axes = zip(
                    *(self._inner_end(w, g, inward[g], pose[g]) for g in range(2)), strict=True
                )
                step, reached = slide_length(ends, axes, allowed)
                for g in range(2):
                    sg = min(step, SLIP_MAX_SEGMENTS * seg - self._slid[w, g])
                    reached &= sg >= step - 1e-12
                    if sg <= 0.0:
                        continue
                    # the held segments move together (a rigid shift keeps their joint closed)
                    shift = sg * _rotate1(Q.conjugate(pose[g][3:7]), axes[g])
                    for k in range(len(self._grasp_segments[w][g])):
                        self._joint_X_p[self._grasp_joint(w, g, k)][:3] += shift
                    self._slid[w, g] += sg
                    slipping = True
                if reached:
                    break
                # sliding along the held segments cannot take up the pull (the rope bends away
                # at a grip): let the innermost segments go, they bend freely, and check again
                for g in range(2):
                    self._hand_over(w, g, inward[g], body_q())
                    handed[w, g] = True
        if handed.any():  # re-held joints start at their new pose: nothing to slide from
            new = self._joint_X_p[self._grasp_jids]
            per = 2 * GRASP_JOINTS_PER_GRIPPER
            for w, g in zip(*np.nonzero(handed), strict=True):
                i0 = w * per + g * GRASP_JOINTS_PER_GRIPPER
                old[i0 : i0 + GRASP_JOINTS_PER_GRIPPER] = new[i0 : i0 + GRASP_JOINTS_PER_GRIPPER]
        if handed.any() or slipping:
            self._push_joints(xp_start=old if slipping else None)
        return slipping

    def _slip_free_distance(self, w: int) -> float:
        """Gripper distance below which world w's two grips cannot stretch the rope between
        them (`_slips` would do nothing): the rope allowed between the held segments less how
        far each inner end can lie from its gripper. inf when not both grips hold."""
        if not all(self._grasp_segments[w][g] for g in range(2)):
            return float("inf")
        seg = 2.0 * self._half[w]
        lo = 0 if min(self._grasp_segments[w][0]) < min(self._grasp_segments[w][1]) else 1
        apart = abs(max(self._grasp_segments[w][lo]) - min(self._grasp_segments[w][1 - lo]))
        allowed = (apart - 1) * seg * (1.0 + SLIP_STRETCH) + SLIP_TOLERANCE * self.params[w].radius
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

    # -- read-out ---------------------------------------------------------------------------

    @_serialized
    def particles_all(self) -> np.ndarray:
        """(W, N, 3) float32 rope points of every world (capsule endpoints, averaged at joints)."""
        import warp as wp

        _, rope_points, _, _ = _kernels()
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
        return self._points.numpy().reshape(self.n_worlds, self.n_points, 3).copy()

    @_serialized
    def segment_axes(self, world: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Capsule centrelines of a world: start points (M, 3) and end points (M, 3)."""
        base = world * self.bodies_per_world
        caps = self.state_0.body_q.numpy()[base : base + self.n_seg].astype(np.float64)
        axis = Q.rotate(caps[:, 3:7], np.array([0.0, 0.0, 1.0]))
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
