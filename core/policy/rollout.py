"""Execute a policy in core.sim from a demo's initial rope state and count crossings.

Open loop (the paper's Figure 1): one chunk predicted from the initial state is played back.
Closed loop: the policy is queried every frame on the simulated rope and the chunks are
temporally ensembled. Crossings are counted by `count_crossings` below (a 2D test on the
particle chain seen from above), not by core.perception, which works on camera images.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


def count_crossings(particles: np.ndarray) -> int:
    """Crossings of the ordered chain (N, 3) projected on the table plane (x, y).

    Counts pairs of non-adjacent segments whose top-down projections intersect; each such pair
    is one over/under crossing of the rope diagram.
    """
    from core.data.polyline import self_intersections

    p = np.asarray(particles, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] < 4:
        return 0
    i, _, _, _ = self_intersections(p, min_gap=2, bounds="open", eps=0.0)
    return len(i)


@dataclass
class RolloutResult:
    """Crossing counts and the simulated rope of one rollout."""

    demo_id: str
    mode: str  # "open-loop" | "closed-loop"
    crossings_before: int
    crossings_after: int
    human_crossings_after: int | None
    n_steps: int
    actions: np.ndarray  # (n_steps, 16) executed
    particles: np.ndarray  # (n_steps + 1, N, 3)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def resolved(self) -> bool:
        return self.crossings_after < self.crossings_before

    def summary(self) -> dict[str, Any]:
        return {
            "demo": self.demo_id,
            "mode": self.mode,
            "n_steps": self.n_steps,
            "crossings_before": self.crossings_before,
            "crossings_after": self.crossings_after,
            "human_crossings_after_same_steps": self.human_crossings_after,
            "fewer_crossings": self.resolved,
            "crossing_counter": "core.policy.rollout.count_crossings (top-down 2D segment test)",
        }


def executable(actions: np.ndarray) -> np.ndarray:
    """Predicted poses made valid for the sim: unit quaternions, openness clipped to [0, 1]."""
    a = np.array(actions, dtype=np.float64, copy=True)
    for q in (slice(3, 7), slice(11, 15)):
        n = np.linalg.norm(a[..., q], axis=-1, keepdims=True)
        a[..., q] = np.where(n > 1e-9, a[..., q] / np.maximum(n, 1e-9), [0.0, 0.0, 0.0, 1.0])
    a[..., [7, 15]] = np.clip(a[..., [7, 15]], 0.0, 1.0)
    return a


def _start_state(demo) -> tuple[np.ndarray, np.ndarray]:
    """(sim start particles, settled observation at frame 0)."""
    from core.perception.derived import initial_particles
    from core.sim.derived import read_playback_particles

    start = np.asarray(initial_particles(demo), dtype=np.float64)
    pb = read_playback_particles(demo)
    obs0 = np.asarray(pb[0], dtype=np.float32) if pb is not None else start.astype(np.float32)
    return start, obs0


def rollout(
    run,
    demo,
    closed_loop: bool = False,
    steps: int | None = None,
    device: str = "cpu",
    compare_human: bool = True,
) -> RolloutResult:
    """Roll a particle policy out in core.sim from the demo's initial state (see module doc)."""
    from core.policy.run import predict_chunk, predict_from_arrays
    from core.sim.playback import playback

    cfg = run.config
    poses = np.asarray(demo.poses(), dtype=np.float64)
    params = demo.rope_params()
    start, _ = _start_state(demo)
    k = cfg.chunk_size
    if not closed_loop:
        chunk = executable(predict_chunk(run, demo, 0))
        n = k if steps is None else min(steps, k)
        traj = np.concatenate([poses[:1], chunk[:n]], axis=0)
        res = playback(start, traj, params, device=device)
        parts, actions = res.particles, chunk[:n]
    else:
        if cfg.variant != "particles":
            raise ValueError("closed-loop rollout needs the particle policy (no rendered views)")
        from core.policy.ensembling import TemporalEnsembler
        from core.sim.rope import RopeSim

        n = steps if steps is not None else 3 * k
        sim = RopeSim(start, params, device=device)
        first_open = poses[0].copy()
        first_open[[7, 15]] = np.maximum(first_open[[7, 15]], 1.0)
        sim.set_grippers(first_open)
        sim.settle(0.5)
        sim.set_grippers(poses[0])
        ens = TemporalEnsembler(k)
        proprio = poses[0].copy()
        frames, acts = [sim.particles().astype(np.float32)], []
        for _ in range(n):
            chunk = predict_from_arrays(run, proprio, particles=frames[-1])
            action = executable(ens.update(chunk))
            sim.step(action)
            proprio = action
            acts.append(action)
            frames.append(sim.particles().astype(np.float32))
        parts, actions = np.stack(frames), np.stack(acts)
    human = None
    if compare_human:
        m = min(len(actions) + 1, len(poses))
        human_res = playback(start, poses[:m], params, device=device)
        human = count_crossings(human_res.particles[-1])
    return RolloutResult(
        demo.id,
        "closed-loop" if closed_loop else "open-loop",
        count_crossings(parts[0]),
        count_crossings(parts[-1]),
        human,
        len(actions),
        np.asarray(actions),
        np.asarray(parts),
    )
