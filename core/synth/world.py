"""The generator's "world": layouts settled and teleoperation executed on the world rope.

The world rope (core.synth.world_rope) is Newton's VBD cable at 4x the twin's segments with
hidden parameters drawn around the catalogue values, so the twin (core.sim's XPBD chain with
the catalogue parameters) differs from it in model, resolution and physics. Layouts are
settled in the world model and their topology checked after settling (a layout whose
crossings changed is discarded); the scripted teleoperation is then executed on it, giving
the ground-truth rope trajectory and the grasp events. `WorldRopeParams.model == "twin"` runs
core.sim itself instead (a world equal to the twin, to check the measures against).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from core.data.polyline import cumulative_arc_length, resample_polyline
from core.synth.knots import (
    KNOT_TYPES,
    KnotLayout,
    TrueCrossing,
    find_crossings,
    make_layout,
    same_topology,
)
from core.synth.world_rope import (
    BENDING_MODES,
    WorldRope,
    WorldRopeParams,
    draw_world_params,
    twin_segments,
    world_params_equal,
    world_playback,
)

SETTLE_SECONDS = 1.0
WORLD_MODELS = ("vbd", "twin")


def world_params(
    params: Any,
    n_particles: int | None = None,
    rng: np.random.Generator | None = None,
    model: str = "vbd",
    bending: str = "solver",
) -> WorldRopeParams:
    """The world rope of catalogue rope `params`: hidden parameters drawn with `rng` (None:
    the catalogue values), Newton's VBD cable (`model` "vbd") at 4x the twin's segments or
    core.sim's model ("twin"); `n_particles` overrides the node count (small test worlds);
    `bending` "calibrated" makes the cable bend as its parameters say (WorldRopeParams)."""
    if model not in WORLD_MODELS:
        raise ValueError(f"unknown world model {model!r}; expected one of {WORLD_MODELS}")
    if bending not in BENDING_MODES:
        raise ValueError(f"unknown world bending {bending!r}; expected one of {BENDING_MODES}")
    wp = (
        world_params_equal(params, model, bending)
        if rng is None
        else draw_world_params(params, rng, bending)
    )
    if model == "twin":
        wp = replace(wp, model="twin", segments=twin_segments(params))
    if n_particles is not None:
        wp = replace(wp, segments=int(n_particles) - 1)
    return wp


def world_node_count(params_world: WorldRopeParams) -> int:
    """How many points the world rope's state has (its nodes; the twin model: particles)."""
    return (
        params_world.segments + 1 if params_world.model == "vbd" else _twin_particles(params_world)
    )


def _twin_particles(params_world: WorldRopeParams) -> int:
    return max(100, params_world.segments + 1)


def _twin_rope(params_world: WorldRopeParams) -> Any:
    """core.sim RopeParams of a "twin"-model world (its true physics, core.sim's capsules)."""
    return params_world.as_rope_params(_twin_particles(params_world))


@dataclass
class SettledLayout:
    """A layout after physical settling: world particles (N,3) and their true crossings."""

    layout: KnotLayout
    particles: np.ndarray
    crossings: list[TrueCrossing]
    attempts: int = 1
    rejected: list[str] = field(default_factory=list)


def check_settled(
    layout: KnotLayout, particles: np.ndarray, radius: float, table_half: tuple[float, float]
) -> str | None:
    """Why a settled rope is not acceptable (changed topology, strands through each other,
    off the table), or None when it is."""
    crossings = find_crossings(particles)
    if not np.all(np.isfinite(particles)):
        return "simulation produced non-finite particles"
    if not same_topology(layout.crossings, crossings):
        return (
            f"topology changed while settling ({len(layout.crossings)} -> {len(crossings)} "
            "crossings or over/under swapped)"
        )
    if any(c.gap < 1.4 * radius for c in crossings):
        return "strands interpenetrate at a crossing after settling"
    if np.any(np.abs(particles[:, 0]) > table_half[0]) or np.any(
        np.abs(particles[:, 1]) > table_half[1]
    ):
        return "rope hangs over the table edge"
    if particles[:, 2].min() < 0.3 * radius:
        return "rope sank into the table"
    return None


class DemoWorld:
    """One demo's world rope: built once (a VBD cable takes seconds to build) and reset for
    every layout tried and for the playback, so a demo never depends on the demos before it."""

    def __init__(self, params_world: WorldRopeParams, device: str = "cpu") -> None:
        self.params = params_world
        self.device = device
        self._rope: WorldRope | None = None

    def rope(self, points: np.ndarray) -> WorldRope:
        """The VBD rope posed along `points`, at rest, grippers parked."""
        if self._rope is None:
            self._rope = WorldRope(points, self.params, device=self.device)
        else:
            self._rope.reset(points)
        return self._rope


def settle_layout(
    layout: KnotLayout,
    params_world: WorldRopeParams,
    seconds: float = SETTLE_SECONDS,
    device: str = "cpu",
    world: DemoWorld | None = None,
) -> np.ndarray:
    """Drop the layout's centerline (resampled to the world rope) in the world and let it rest."""
    x0 = resample_polyline(layout.centerline, world_node_count(params_world))
    if params_world.model == "twin":
        from core.sim.rope import RopeSim

        sim = RopeSim(x0, _twin_rope(params_world), device=device, segments=params_world.segments)
    else:
        sim = (world or DemoWorld(params_world, device)).rope(x0)
    return np.asarray(sim.settle(seconds), dtype=np.float64)


def make_settled_layout(
    kind: str,
    params_world: WorldRopeParams,
    rng: np.random.Generator,
    max_tries: int = 6,
    seconds: float = SETTLE_SECONDS,
    table_half: tuple[float, float] = (0.55, 0.4),
    device: str = "cpu",
    world: DemoWorld | None = None,
) -> SettledLayout:
    """A layout of `kind` that kept its over/under structure through physical settling.

    Layouts that change topology are discarded and a new one is drawn (up to `max_tries`).
    """
    if kind not in KNOT_TYPES:
        raise ValueError(f"unknown knot kind {kind!r}; expected one of {KNOT_TYPES}")
    rejected = []
    for attempt in range(1, max_tries + 1):
        layout = make_layout(kind, params_world.length, params_world.radius, rng)
        particles = settle_layout(layout, params_world, seconds, device, world)
        why = check_settled(layout, particles, params_world.radius, table_half)
        if why is None:
            return SettledLayout(layout, particles, find_crossings(particles), attempt, rejected)
        rejected.append(why)
    raise RuntimeError(
        f"no {kind!r} layout survived settling in {max_tries} tries: {'; '.join(rejected)}"
    )


def execute(
    particles0: np.ndarray,
    poses30: np.ndarray,
    params_world: WorldRopeParams,
    settle_seconds: float = 0.2,
    device: str = "cpu",
    world: DemoWorld | None = None,
):
    """Play the 30 Hz teleoperation on the world rope; returns core.sim's PlaybackResult."""
    x0 = np.asarray(particles0, dtype=np.float64)
    poses = np.asarray(poses30, dtype=np.float64)
    if params_world.model == "twin":
        from core.sim.playback import playback

        return playback(
            x0,
            poses,
            _twin_rope(params_world),
            device=device,
            settle_seconds=settle_seconds,
            segments=params_world.segments,
        )
    sim = (world or DemoWorld(params_world, device)).rope(x0)
    return world_playback(x0, poses, params_world, settle_seconds=settle_seconds, sim=sim)


@dataclass
class DragScene:
    """A straight rope settled in the world, one end dragged sideways, let go, left to rest."""

    start: np.ndarray  # (100, 3) the settled rope resampled for the twin
    poses: np.ndarray  # (T, 16) the trajectory
    nodes: np.ndarray  # (T, S+1, 3) the world rope
    sim: Any  # the WorldRope after the run (its bodies' last velocities)


def drag_end_scene(
    params: Any,
    bending: str = "solver",
    sideways: float = 0.25,
    frames: int = 90,
    rest_frames: int = 60,
    settle_seconds: float = 0.5,
) -> DragScene:
    """Run the world on a simple, repeatable probe of contact and bending: catalogue rope
    `params` lies straight, a gripper drags one end `sideways` [m] (3 cm lift) over `frames`,
    opens, and the rope rests `rest_frames` more (core.sim.scenes.drag_end_trajectory)."""
    from core.sim.scenes import drag_end_trajectory, straight_layout
    from core.synth.world_rope import WorldRope, world_playback

    wp = world_params(params, bending=bending)
    sim = WorldRope(straight_layout(params, 100), wp)
    settled = sim.settle(settle_seconds)
    start = resample_polyline(settled.astype(np.float64), 100)
    goal = (start[0, 0] + 0.05, start[0, 1] + sideways)
    drag = drag_end_trajectory(start, goal, frames=frames, lift=0.03)
    poses = np.concatenate([drag, np.repeat(drag[-1:], rest_frames, 0)])
    nodes = world_playback(settled, poses, wp, settle_seconds=0.0, sim=sim).particles
    return DragScene(start, poses, nodes, sim)


def grasp_events(grasped: np.ndarray, t: np.ndarray, particles: np.ndarray, poses30: np.ndarray):
    """Grasp and release events from the per-frame grasp flags (T,2) of a playback.

    Each event: {"arm", "type": "grasp"|"release", "frame", "t", "s"} where `s` is the
    arc-length fraction of the rope point nearest the gripper at that frame.
    """
    events = []
    arms = ("left", "right")
    g = np.asarray(grasped, dtype=bool)
    for k, arm in enumerate(arms):
        prev = False
        for f in range(len(g)):
            if g[f, k] != prev:
                tcp = poses30[f, 8 * k : 8 * k + 3]
                p = particles[f]
                seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
                s = cumulative_arc_length(p) / max(seg.sum(), 1e-12)
                i = int(np.argmin(np.linalg.norm(p - tcp, axis=1)))
                events.append(
                    {
                        "arm": arm,
                        "type": "grasp" if g[f, k] else "release",
                        "frame": int(f),
                        "t": float(t[f]),
                        "s": float(s[i]),
                        "distance": float(np.linalg.norm(p[i] - tcp)),
                    }
                )
                prev = bool(g[f, k])
    return sorted(events, key=lambda e: (e["frame"], e["arm"]))


SNAPSHOT_DELAY_FRAMES = 10  # a later snapshot is taken 1/3 s after a release (grippers away)


def later_snapshot_frames(
    events: list[dict[str, Any]], n_frames: int, delay: int = SNAPSHOT_DELAY_FRAMES
) -> list[int]:
    """Frames of the snapshots taken at the end of each macro action: `delay` frames after
    each release (releases closer together than `delay` share one), within the demo."""
    frames: list[int] = []
    for e in sorted(events, key=lambda e: e["frame"]):
        if e["type"] != "release":
            continue
        f = min(int(e["frame"]) + delay, n_frames - 1)
        if frames and f - frames[-1] < delay:
            frames[-1] = f
        else:
            frames.append(f)
    return frames
