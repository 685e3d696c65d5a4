"""The warp kernels of the rope twin (compiled on first use) and the lock every launch holds."""

from __future__ import annotations

import functools
import os
import threading
from functools import cache


@cache
def kernels():
    """(set_gripper_poses, rope_points, chain_project, slide_grasps), compiled once."""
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


# Warp's CPU graph capture is process-wide: kernels launched by any thread while one RopeSim
# captures land in its graph ("Graph capture already in progress" or a corrupted graph). The
# inspector simulates several demos at once in threads, so every RopeSim entry point that
# launches kernels holds this lock.
WARP_LOCK = threading.RLock()


def serialized(fn):
    """Run `fn` holding WARP_LOCK (every RopeSim entry point that launches kernels)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with WARP_LOCK:
            return fn(*args, **kwargs)

    return wrapper
