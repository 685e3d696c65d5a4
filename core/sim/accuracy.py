"""Physical accuracy probes of the rope twin: a rope hung between two grips (stretch, sag against
the inextensible catenary), a rope lifted by one end (stretch), a two-hand lift of a rope with a
crossing (stretch, self-contact margin). The physics tests assert on them and
benchmarks/sim_bench.py tabulates them per solver setting.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.optimize import brentq

from core.data.rope_params import RopeParams
from core.sim.scenes import crossing_layout, pose16, straight_layout, two_hand_trajectory


def rope_length(points: np.ndarray) -> float:
    """Polyline length of (N, 3) points."""
    return float(np.linalg.norm(np.diff(np.asarray(points, np.float64), axis=0), axis=1).sum())


def catenary_sag(length: float, span: float) -> float:
    """Sag of an inextensible, perfectly flexible chain of `length` hung over a level `span`."""
    a = brentq(lambda a: 2 * a * np.sinh(span / (2 * a)) - length, span / 1000, 1e4)
    return float(a * (np.cosh(span / (2 * a)) - 1))


def _sim(points: np.ndarray, params: RopeParams, sim_kw: dict):
    """A RopeSim, or what `sim_kw["make"](points, params)` builds (another rope model with the
    same read-out: benchmarks/rope_model_bench.py)."""
    from core.sim.rope import RopeSim

    kw = dict(sim_kw)
    make = kw.pop("make", None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if make is not None:
            return make(points, params, **kw)
        return RopeSim(points, params, "cpu", **kw)


def hang(
    params: RopeParams, span: float, n: int | None = None, height: float = 0.5, **sim_kw
) -> dict:
    """Both ends grasped, lifted `height` and brought to `span` x rest length apart (2 s), then
    held still (3 s). Returns the rope's mean stretch |length / rest - 1| over the last second,
    and the sag of the free rope between the grips against the catenary of its rest length over
    the same span (`sag_error` relative)."""
    pts = straight_layout(params, n)
    sim = _sim(pts, params, sim_kw)
    a, b = pts[0].copy(), pts[-1].copy()
    sim.set_grippers(pose16(a, 0.0, b, 0.0))
    inward = (params.length - span * params.length) / 2
    la, lb = a, b
    for t in range(1, 61):
        s = t / 60
        s = s * s * (3 - 2 * s)
        la = a + s * np.array([inward, 0.0, height])
        lb = b + s * np.array([-inward, 0.0, height])
        sim.step(pose16(la, 0.0, lb, 0.0))
    lengths, sags = [], []
    for t in range(90):
        sim.step(pose16(la, 0.0, lb, 0.0))
        if t >= 60:
            p = sim.particles().astype(np.float64)
            lengths.append(rope_length(p))
            sags.append(p[:, 2].min())
    held = sim.grasped_segments()
    if not (held[0] and held[1]):
        raise RuntimeError(f"hang at span {span}: a grip let go ({held})")
    starts, ends = sim.segment_axes()
    lo, hi = max(held[0]), min(held[1])
    left, right = ends[lo], starts[hi]  # where the rope leaves the grips
    free_rest = (hi - lo - 1) * params.length / sim.n_seg
    free_span = float(np.linalg.norm((right - left)[:2]))
    sag = 0.5 * (left[2] + right[2]) - float(np.mean(sags))
    expect = catenary_sag(free_rest, free_span)
    return {
        "span": span,
        "stretch": abs(float(np.mean(lengths)) / params.length - 1.0),
        "sag": sag,
        "catenary_sag": expect,
        "sag_error": (sag - expect) / expect,
    }


def lift(params: RopeParams, n: int | None = None, height: float = 1.0, **sim_kw) -> dict:
    """One end grasped and lifted `height` (2 s) so the rope hangs straight down, held (3 s):
    mean stretch over the last second, and the rope's lowest point above the table."""
    pts = straight_layout(params, n)
    sim = _sim(pts, params, sim_kw)
    a = pts[0].copy()
    park = np.array([0.6, -0.3, 0.4])
    sim.set_grippers(pose16(a, 0.0, park, 1.0))
    top = a
    for t in range(1, 61):
        s = t / 60
        s = s * s * (3 - 2 * s)
        top = a + s * np.array([0.0, 0.0, height])
        sim.step(pose16(top, 0.0, park, 1.0))
    lengths = []
    for t in range(90):
        sim.step(pose16(top, 0.0, park, 1.0))
        if t >= 60:
            lengths.append(rope_length(sim.particles()))
    p = sim.particles()
    return {
        "stretch": abs(float(np.mean(lengths)) / params.length - 1.0),
        "lowest": float(p[:, 2].min()),
        "held": bool(sim.grasped_all()[0, 0]),
    }


def two_hand_lift(params: RopeParams, n: int | None = None, frames: int = 120, **sim_kw) -> dict:
    """A rope laid with one crossing, both ends grasped, lifted 12 cm and wobbled: the worst
    stretch over the run and the closest approach of non-neighbouring capsules (in radii; 2.0 =
    touching)."""
    pts = crossing_layout(params, n)
    traj = two_hand_trajectory(pts, frames=frames, lift=0.12)
    sim = _sim(pts, params, sim_kw)
    sim.set_grippers(traj[0])
    stretch, margin = 0.0, np.inf
    for t in range(1, frames):
        sim.step(traj[t])
        stretch = max(stretch, abs(rope_length(sim.particles()) / params.length - 1.0))
        margin = min(margin, sim.min_strand_distance() / params.radius)
    return {
        "max_stretch": stretch,
        "min_margin_r": float(margin),
        "finite": bool(np.isfinite(sim.particles()).all()),
    }


def drag_over(params: RopeParams, n: int = 40, **sim_kw) -> dict:
    """A U-laid rope's end lifted 3 cm and dragged across its other strand (2 s): the closest
    approach of non-neighbouring capsules (radii) and whether the end got across."""
    from core.sim.scenes import drag_end_trajectory, hairpin_layout

    pts = hairpin_layout(params, n)
    sim = _sim(pts, params, sim_kw)
    settled = sim.settle(0.3)
    target = (settled[0, 0] + 0.1, settled[:, 1].max() + 0.14)
    traj = drag_end_trajectory(settled, target, frames=60, lift=0.03)
    sim.set_grippers(traj[0])
    margin, crossed = np.inf, False
    for t in range(1, len(traj)):
        sim.step(traj[t])
        margin = min(margin, sim.min_strand_distance() / params.radius)
        crossed |= bool(sim.particles()[0, 1] > settled[:, 1].max())
    return {"min_margin_r": float(margin), "crossed": crossed}


def pull_apart(params: RopeParams, n: int = 40, **sim_kw) -> dict:
    """A slack rope (an arc, ends 0.7 L apart) grasped 10 % in from each end and pulled apart on
    the table to 5 % past the rope between the grips (2 s), held (1 s): the worst length change,
    how straight the rope between the grips ends (chord / length), whether both still hold, and
    how far the rope came from a gripper's centre at worst (a grip that gives, not slides)."""
    from scipy.optimize import brentq as solve

    from core.sim.geometry import prepare_initial

    c = 0.7 * params.length
    big_r = solve(lambda R: 2 * R * np.arcsin(c / (2 * R)) - params.length, c / 2 + 1e-6, 100.0)
    phi = np.arcsin(c / (2 * big_r))
    ang = np.linspace(-phi, phi, 400)
    z = np.full(400, params.radius)
    arc = np.stack([big_r * np.sin(ang), big_r * (np.cos(ang) - np.cos(phi)), z])
    pts = prepare_initial(arc.T, params, n)
    k = n // 10
    between = rope_length(pts[k : n - k])
    a, b = pts[k].copy(), pts[-1 - k].copy()
    sim = _sim(pts, params, sim_kw)
    sim.set_grippers(pose16(a, 0.0, b, 0.0))
    held0 = sim.grasped_segments()
    mid, u = 0.5 * (a + b), (b - a) / np.linalg.norm(b - a)
    span0, span1 = float(np.linalg.norm(b - a)), 1.05 * between
    worst, gap = 0.0, 0.0
    for t in range(1, 91):
        span = span0 + min(t / 60, 1.0) * (span1 - span0)
        tcps = (mid - u * span / 2, mid + u * span / 2)
        sim.step(pose16(tcps[0], 0.0, tcps[1], 0.0))
        p = sim.particles().astype(np.float64)
        worst = max(worst, abs(rope_length(p) / params.length - 1))
        gap = max(gap, *(np.linalg.norm(p - tcp, axis=1).min() for tcp in tcps))
    m = len(p) // 10
    inner = p[m : len(p) - m]
    return {
        "worst_stretch": worst,
        "straight": float(np.linalg.norm(inner[-1] - inner[0]) / rope_length(inner)),
        "held": bool(sim.grasped_all()[0].all()),
        "slid": sim.grasped_segments() != held0,
        "grip_gap": float(gap),
    }


def heavy_cantilever_drop(bend: float, weight_per_m: float, free: float) -> float:
    """Tip drop [m] of an inextensible heavy cantilever (elastica, clamped horizontal) of length
    `free` [m], bending stiffness `bend` [N m^2], weight `weight_per_m` [N/m]: the reference the
    cantilever probe reads each model's bending stiffness from. Solved in arc length / free for
    the load qL^3/EI, by continuation from a nearly straight beam."""
    from scipy.integrate import solve_bvp

    s = np.linspace(0.0, 1.0, 201)
    y = np.zeros((3, s.size))  # theta (down from horizontal), d theta / ds, drop / free
    target = weight_per_m * free**3 / bend
    for load in np.geomspace(min(1.0, target), target, max(2, int(np.log(max(target, 1.0)) * 6))):

        def rhs(u, v, load=load):
            return np.vstack([v[1], -load * (1.0 - u) * np.cos(v[0]), np.sin(v[0])])

        sol = solve_bvp(rhs, lambda a, b: np.array([a[0], b[1], a[2]]), s, y, tol=1e-6)
        if not sol.success:
            raise RuntimeError(f"elastica did not solve at load {load:.3g}: {sol.message}")
        y = sol.sol(s)
    return float(y[2, -1] * free)


def apparent_bend_stiffness(drop: float, weight_per_m: float, free: float) -> float:
    """The bending stiffness [N m^2] whose elastica drops its tip by `drop` over `free`."""
    if not 0.0 < drop < free:
        raise ValueError(f"a tip drop of {drop:.4f} m over {free:.4f} m has no elastica")
    return float(
        np.exp(
            brentq(
                lambda lg: heavy_cantilever_drop(np.exp(lg), weight_per_m, free) - drop,
                np.log(1e-9),
                np.log(1e2),
                xtol=1e-4,
            )
        )
    )


def cantilever(
    params: RopeParams, free: float = 0.15, height: float = 0.4, n: int | None = None, **sim_kw
) -> dict:
    """The rope grasped `free` from one end and lifted `height` (2 s), held (3 s): the short end
    stands out as a heavy cantilever. Returns its free length from the grip's edge, the tip's
    drop below that edge and the bending stiffness an elastica needs for that drop, so models
    (the twin, the world's cable) can be compared in the parameter's own units."""
    from core.sim.scenes import PARK_RIGHT

    pts = straight_layout(params, n)
    sim = _sim(pts, params, sim_kw)
    grip = pts[0] + np.array([free, 0.0, 0.0])
    sim.set_grippers(pose16(grip, 0.0, PARK_RIGHT, 1.0))
    top = grip
    for t in range(1, 61):
        s = t / 60
        top = grip + s * s * (3 - 2 * s) * np.array([0.0, 0.0, height])
        sim.step(pose16(top, 0.0, PARK_RIGHT, 1.0))
    for _ in range(90):
        sim.step(pose16(top, 0.0, PARK_RIGHT, 1.0))
    held = sim.grasped_segments()[0]
    if not held:
        raise RuntimeError("cantilever: the grip let go")
    starts, ends = sim.segment_axes()
    p = sim.particles().astype(np.float64)
    lo = min(held)
    edge = (
        starts[lo]
        if np.linalg.norm(starts[lo] - p[0]) < np.linalg.norm(ends[lo] - p[0])
        else ends[lo]
    )
    free_len = float(np.sum(np.linalg.norm(ends[:lo] - starts[:lo], axis=1)))
    drop = float(edge[2] - p[0, 2])
    weight = params.mass_per_m * 9.81
    try:
        bend = apparent_bend_stiffness(drop, weight, free_len)
    except ValueError:
        bend = float("nan")
    return {"free": free_len, "drop": drop, "apparent_bend": bend, "held": len(held)}
