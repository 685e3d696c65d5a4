"""The warp kernels of the rope twin (compiled on first use) and the lock every launch holds."""

from __future__ import annotations

import functools
import os
import threading
from functools import cache


def quiet_warp() -> None:
    """No start-up banner and no per-module "load took N ms" lines (they drown the CLI's
    output); ROPETWIN_WARP_VERBOSE=1 keeps them. Call before the first Newton model is built."""
    import warp as wp

    if not os.environ.get("ROPETWIN_WARP_VERBOSE"):
        wp.config.quiet = True
        wp.config.log_level = getattr(wp, "LOG_WARNING", wp.config.log_level)


@cache
def kernels():
    """(set_gripper_poses, rope_points, rod_solve, slide_grasps), compiled once."""
    import warp as wp

    quiet_warp()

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
        b = w * bodies_per_world + i
        x = wp.transform_point(body_q[b], wp.vec3(0.0, 0.0, u))
        # a point on a joint is the mean of both capsule ends there (contacts, solved after the
        # rod, can leave a joint open by a fraction of a millimetre)
        tol = 1.0e-4 * sl
        if u <= -0.5 * sl + tol and i > 0:
            x = 0.5 * (x + wp.transform_point(body_q[b - 1], wp.vec3(0.0, 0.0, 0.5 * sl)))
        elif u >= 0.5 * sl - tol and i < n_seg - 1:
            x = 0.5 * (x + wp.transform_point(body_q[b + 1], wp.vec3(0.0, 0.0, -0.5 * sl)))
        out[tid] = x

    @wp.func
    def inv_inertia_world(q: wp.quat, inv_I: wp.mat33):
        r = wp.quat_to_matrix(q)
        return r * inv_I * wp.transpose(r)

    @wp.func
    def bend_twist(qa: wp.quat, qb: wp.quat):
        # rotation vector of qa^-1 qb in a's frame: (bend x, bend y, twist z); 0 when straight
        qr = wp.quat_inverse(qa) * qb
        v = wp.vec3(qr[0], qr[1], qr[2])
        w = qr[3]
        if w < 0.0:
            v = -v
            w = -w
        s = wp.length(v)
        if s < 1.0e-9:
            return 2.0 * v
        return v * (2.0 * wp.atan2(s, w) / s)

    @wp.func
    def blocks(p: wp.mat33, q: wp.mat33, r: wp.mat33, t: wp.mat33):
        # the 6x6 matrix [[p, q], [r, t]] (rows and columns: angular, then linear)
        m = wp.spatial_matrix()
        for i in range(3):
            for j in range(3):
                m[i, j] = p[i, j]
                m[i, j + 3] = q[i, j]
                m[i + 3, j] = r[i, j]
                m[i + 3, j + 3] = t[i, j]
        return m

    @wp.func
    def block(m: wp.spatial_matrix, r0: int, c0: int):
        b = wp.mat33()
        for i in range(3):
            for j in range(3):
                b[i, j] = m[r0 + i, c0 + j]
        return b

    @wp.func
    def inverse6(m: wp.spatial_matrix):
        # inverse of a symmetric positive definite 6x6 by its Schur complement in 3x3 blocks
        pi = wp.inverse(block(m, 0, 0))
        q = block(m, 0, 3)
        r = block(m, 3, 0)
        si = wp.inverse(block(m, 3, 3) - r * pi * q)
        piq = pi * q
        rpi = r * pi
        return blocks(pi + piq * si * rpi, -piq * si, -si * rpi, si)

    @wp.func
    def eliminate(
        j: int,
        base: int,
        d: wp.spatial_matrix,
        u: wp.spatial_matrix,
        y: wp.spatial_vector,
        s_inv: wp.array(dtype=wp.spatial_matrix),
        upper: wp.array(dtype=wp.spatial_matrix),
        rhs: wp.array(dtype=wp.spatial_vector),
    ):
        # one forward step of the block Thomas algorithm (row j of a block tridiagonal system)
        if j > 0:
            g = wp.transpose(upper[base + j - 1]) * s_inv[base + j - 1]
            d = d - g * upper[base + j - 1]
            y = y - g * rhs[base + j - 1]
        s_inv[base + j] = inverse6(d)
        upper[base + j] = u
        rhs[base + j] = y

    @wp.func
    def back_substitute(
        nj: int,
        base: int,
        s_inv: wp.array(dtype=wp.spatial_matrix),
        upper: wp.array(dtype=wp.spatial_matrix),
        rhs: wp.array(dtype=wp.spatial_vector),
        lam: wp.array(dtype=wp.spatial_vector),
    ):
        nxt = wp.spatial_vector()
        for k in range(nj):
            j = nj - 1 - k
            nxt = s_inv[base + j] * (rhs[base + j] - upper[base + j] * nxt)
            lam[base + j] = nxt

    @wp.func
    def move_body(
        body_q: wp.array(dtype=wp.transform),
        body_qd: wp.array(dtype=wp.spatial_vector),
        b: int,
        dx: wp.vec3,
        dw: wp.vec3,
        inv_dt: float,
    ):
        q = body_q[b]
        rot = wp.transform_get_rotation(q)
        rot = wp.normalize(rot + 0.5 * wp.quat(dw[0], dw[1], dw[2], 0.0) * rot)
        body_q[b] = wp.transform(wp.transform_get_translation(q) + dx, rot)
        body_qd[b] = body_qd[b] + wp.spatial_vector(dx * inv_dt, dw * inv_dt)

    @wp.kernel
    def rod_solve(
        body_q: wp.array(dtype=wp.transform),
        body_qd: wp.array(dtype=wp.spatial_vector),
        inv_m: wp.array(dtype=float),
        inv_I: wp.array(dtype=wp.mat33),
        pinned: wp.array(dtype=int),
        seg: wp.array(dtype=float),
        rod: wp.array(dtype=wp.vec3),
        n_seg: int,
        bodies_per_world: int,
        passes: int,
        axial_stiffness: float,
        dt: float,
        s_inv: wp.array(dtype=wp.spatial_matrix),
        upper: wp.array(dtype=wp.spatial_matrix),
        rhs: wp.array(dtype=wp.spatial_vector),
        lam: wp.array(dtype=wp.spatial_vector),
    ):
        # The rope's joints, solved directly along the chain (one thread per rope): each joint's
        # compliant, damped bend/twist and its nearly rigid point constraint together, six rows
        # a joint (Deul et al. 2018's direct rod solver). Solving bending apart from stretch let
        # gravity undo a stiff bend one pass at a time (the rope realised at most ~2e-4 N m^2).
        # The linearised system (J W J^T + compliance) lambda = -C is block tridiagonal (6x6
        # blocks) and eliminated end to end, so tension and moment reach the whole rope in one
        # pass; held (pinned) capsules do not move. Compliance and damping follow XPBD (Macklin
        # et al. 2016); the damped angular rows are divided by (1 + damping / dt), which keeps
        # the system symmetric. The stretch compliance (an axial stiffness EA) keeps it regular
        # where two grips hold the rope straight and taut.
        w = wp.tid()
        base = w * bodies_per_world
        sb = w * n_seg
        h = 0.5 * seg[w]
        nj = n_seg - 1
        inv_dt = 1.0 / dt
        eye = wp.identity(n=3, dtype=float)
        zero = wp.mat33(0.0)
        k = rod[w]  # (compliance of bend, of twist [rad / N m], damping time [s])
        scale = 1.0 + k[2] * inv_dt
        a_bend = k[0] * inv_dt * inv_dt / scale
        a_twist = k[1] * inv_dt * inv_dt / scale
        a_stretch = seg[w] / axial_stiffness * inv_dt * inv_dt  # XPBD compliance of a joint
        for _ in range(passes):
            for j in range(nj):
                ia = base + j
                ib = ia + 1
                rota = wp.transform_get_rotation(body_q[ia])
                rotb = wp.transform_get_rotation(body_q[ib])
                ra = wp.quat_to_matrix(rota)
                arm_a = wp.quat_rotate(rota, wp.vec3(0.0, 0.0, h))
                arm_b = wp.quat_rotate(rotb, wp.vec3(0.0, 0.0, -h))
                c_ang = ra * bend_twist(rota, rotb)
                dc = wp.spatial_bottom(body_qd[ib]) - wp.spatial_bottom(body_qd[ia])
                c_pos = (wp.transform_get_translation(body_q[ib]) + arm_b) - (
                    wp.transform_get_translation(body_q[ia]) + arm_a
                )
                aa = ra * wp.diag(wp.vec3(a_bend, a_bend, a_twist)) * wp.transpose(ra)
                ap = zero
                pp = a_stretch * eye
                u = wp.spatial_matrix()
                y = wp.spatial_vector(-(c_ang + k[2] * dc) / scale, -c_pos)
                if pinned[ia] == 0:
                    iw = inv_inertia_world(rota, inv_I[ia])
                    sa = wp.skew(arm_a)
                    aa = aa + iw
                    ap = ap + iw * sa
                    pp = pp + inv_m[ia] * eye + sa * iw * wp.transpose(sa)
                if pinned[ib] == 0:
                    iw = inv_inertia_world(rotb, inv_I[ib])
                    sk = wp.skew(arm_b)
                    aa = aa + iw
                    ap = ap + iw * sk
                    pp = pp + inv_m[ib] * eye + sk * iw * wp.transpose(sk)
                    if j + 1 < nj:
                        sn = wp.skew(wp.quat_rotate(rotb, wp.vec3(0.0, 0.0, h)))
                        u = blocks(
                            -iw,
                            iw * wp.transpose(sn),
                            sk * iw,
                            -inv_m[ib] * eye - sk * iw * wp.transpose(sn),
                        )
                elif pinned[ia] != 0:  # both held: nothing moves
                    aa = eye
                    ap = zero
                    pp = eye
                    y = wp.spatial_vector()
                eliminate(j, sb, blocks(aa, ap, wp.transpose(ap), pp), u, y, s_inv, upper, rhs)
            back_substitute(nj, sb, s_inv, upper, rhs, lam)
            for i in range(n_seg):
                if pinned[base + i] == 0:
                    rot = wp.transform_get_rotation(body_q[base + i])
                    lin = wp.vec3(0.0)
                    ang = wp.vec3(0.0)
                    if i > 0:
                        lp = lam[sb + i - 1]
                        lin = lin + wp.spatial_bottom(lp)
                        ang = ang + wp.spatial_top(lp)
                        arm = wp.quat_rotate(rot, wp.vec3(0.0, 0.0, -h))
                        ang = ang + wp.cross(arm, wp.spatial_bottom(lp))
                    if i < nj:
                        ln = lam[sb + i]
                        lin = lin - wp.spatial_bottom(ln)
                        ang = ang - wp.spatial_top(ln)
                        arm = wp.quat_rotate(rot, wp.vec3(0.0, 0.0, h))
                        ang = ang - wp.cross(arm, wp.spatial_bottom(ln))
                    dw = inv_inertia_world(rot, inv_I[base + i]) * ang
                    move_body(body_q, body_qd, base + i, inv_m[base + i] * lin, dw, inv_dt)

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

    return set_gripper_poses, rope_points, rod_solve, slide_grasps


@cache
def predict_kernel():
    """The rod step's inertial prediction (compiled once): each free body's pose after one
    substep of Newton's integrate (gravity, velocity, gyroscopic term), into `pred`."""
    import warp as wp

    kernels()  # the module's warp settings

    @wp.kernel
    def predict(
        body_q: wp.array(dtype=wp.transform),
        body_qd: wp.array(dtype=wp.spatial_vector),
        body_com: wp.array(dtype=wp.vec3),
        inertia: wp.array(dtype=wp.mat33),
        inv_I: wp.array(dtype=wp.mat33),
        inv_m: wp.array(dtype=float),
        body_world: wp.array(dtype=wp.int32),
        gravity: wp.array(dtype=wp.vec3),
        dt: float,
        pred: wp.array(dtype=wp.transform),
    ):
        # the same update as Newton's integrate_rigid_body (semi-implicit Euler, no forces but
        # gravity): the rod is then solved where XPBD's integrate will put the bodies
        tid = wp.tid()
        q = body_q[tid]
        if inv_m[tid] == 0.0:
            pred[tid] = q
            return
        r0 = wp.transform_get_rotation(q)
        com = body_com[tid]
        x0 = wp.transform_point(q, com)
        v1 = wp.spatial_top(body_qd[tid]) + gravity[body_world[tid]] * dt
        x1 = x0 + v1 * dt
        wb = wp.quat_rotate_inv(r0, wp.spatial_bottom(body_qd[tid]))
        tb = -wp.cross(wb, inertia[tid] * wb)
        w1 = wp.quat_rotate(r0, wb + inv_I[tid] * tb * dt)
        r1 = wp.normalize(r0 + wp.quat(w1, 0.0) * r0 * 0.5 * dt)
        pred[tid] = wp.transform(x1 - wp.quat_rotate(r1, com), r1)

    return predict


@cache
def rolling_kernel():
    """Rolling resistance, which neither of Newton's solvers gives rigid capsules (VBD does not
    read ShapeConfig.mu_rolling; compiled once): each listed body at or below its `z_touch`
    height keeps the fraction `keep` of its spin about its own (z) axis; run after a substep."""
    import warp as wp

    kernels()  # the module's warp settings

    @wp.kernel
    def resist_rolling(
        body_ids: wp.array(dtype=int),
        z_touch: wp.array(dtype=float),
        keep: float,
        body_q: wp.array(dtype=wp.transform),
        body_qd: wp.array(dtype=wp.spatial_vector),
    ):
        tid = wp.tid()
        b = body_ids[tid]
        x = body_q[b]
        if wp.transform_get_translation(x)[2] > z_touch[tid]:
            return
        axis = wp.quat_rotate(wp.transform_get_rotation(x), wp.vec3(0.0, 0.0, 1.0))
        v = wp.spatial_top(body_qd[b])
        w = wp.spatial_bottom(body_qd[b])
        body_qd[b] = wp.spatial_vector(v, w - axis * (wp.dot(w, axis) * (1.0 - keep)))

    return resist_rolling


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
