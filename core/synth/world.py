"""The generator's "world" rope: the rope's own parameters at a finer discretisation.

Layouts are settled physically in core.sim so their over/under is what a real rope would
hold; the topology is checked after settling (a layout whose crossings changed is discarded).
The scripted teleoperation is then executed on the same world rope, giving the ground-truth
rope trajectory and the grasp events. The twin (100 particles) never sees this rope directly,
so there is a real model gap between twin and world.
"""

from __future__ import annotations

from dataclasses import dataclass, field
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

WORLD_PARTICLES = 150
SETTLE_SECONDS = 1.0


def world_params(params: Any, n_particles: int = WORLD_PARTICLES) -> Any:
    """The world rope: same physical parameters as `params`, `n_particles` particles."""
    return params.with_(n_particles=int(n_particles))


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


def settle_layout(
    layout: KnotLayout, params_world: Any, seconds: float = SETTLE_SECONDS, device: str = "cpu"
) -> np.ndarray:
    """Drop the layout's centerline (resampled to the world rope) in core.sim and let it rest."""
    from core.sim.rope import RopeSim

    x0 = resample_polyline(layout.centerline, params_world.n_particles)
    sim = RopeSim(x0, params_world, device=device)
    return np.asarray(sim.settle(seconds), dtype=np.float64)


def make_settled_layout(
    kind: str,
    params_world: Any,
    rng: np.random.Generator,
    max_tries: int = 6,
    seconds: float = SETTLE_SECONDS,
    table_half: tuple[float, float] = (0.55, 0.4),
    device: str = "cpu",
) -> SettledLayout:
    """A layout of `kind` that kept its over/under structure through physical settling.

    Layouts that change topology are discarded and a new one is drawn (up to `max_tries`).
    """
    if kind not in KNOT_TYPES:
        raise ValueError(f"unknown knot kind {kind!r}; expected one of {KNOT_TYPES}")
    rejected = []
    for attempt in range(1, max_tries + 1):
        layout = make_layout(kind, params_world.length, params_world.radius, rng)
        particles = settle_layout(layout, params_world, seconds=seconds, device=device)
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
    params_world: Any,
    settle_seconds: float = 0.2,
    device: str = "cpu",
):
    """Play the 30 Hz teleoperation on the world rope; returns core.sim's PlaybackResult."""
    from core.sim.playback import playback

    return playback(
        np.asarray(particles0, dtype=np.float64),
        np.asarray(poses30, dtype=np.float64),
        params_world,
        device=device,
        settle_seconds=settle_seconds,
    )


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
