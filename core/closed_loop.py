"""Closed-loop evaluation over a split: each policy drives the twin from each demo's start.

For every demo the twin (core.sim, one Newton world per demo, all stepped together) starts from
the demo's start rope (the latest revision, else perception: what its playback started from),
settles as a playback does, and then at every frame the policy sees the simulated state (rope
particles, or wrist views rendered from the twin for the image variants) and the last executed
action as proprio; its chunks are temporally ensembled (ACT) and the action executed, for as
many frames as the human's demo has. Reported per demo and over the split: whether the knot is
undone at the end (no crossings left: `core.policy.rollout.count_crossings`, top-down), and the
final rope's mean point distance to the human's (the demo's playback, final frame). The same
loop fed the human's own actions (`human_actor`) is the reference: it replays the playback.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.policy.dataset import DemoArrays, resample_particles
from core.policy.rollout import count_crossings, executable

# actor(proprio (W,16), particles (W,N,3), observe) -> chunks (W,k,16); `observe()` renders the
# wrist views {"images": (W,V,H,W,3) uint8, "depth": (W,V,H,W) mm} for image policies.
Actor = Callable[[np.ndarray, np.ndarray, Callable[[], dict]], np.ndarray]


@dataclass
class ClosedLoopDemo:
    """One demo's closed-loop outcome."""

    demo_id: str
    n_steps: int
    crossings_start: int
    crossings_end: int
    human_crossings_end: int
    final_distance_mm: float  # mean point distance of the final rope to the human's
    final_particles: np.ndarray  # (N, 3)
    actions: np.ndarray  # (n_steps, 16) executed, after ensembling

    @property
    def knot_undone(self) -> bool:
        return self.crossings_end == 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "demo": self.demo_id,
            "n_steps": self.n_steps,
            "crossings_start": self.crossings_start,
            "crossings_end": self.crossings_end,
            "knot_undone": self.knot_undone,
            "human_crossings_end": self.human_crossings_end,
            "human_knot_undone": self.human_crossings_end == 0,
            "final_distance_to_human_mm": self.final_distance_mm,
        }


def human_actor(demos: Sequence[DemoArrays], chunk_size: int) -> Actor:
    """The human's own actions as chunks (the reference: replays each demo's playback)."""
    acts = [d.actions() for d in demos]
    step = [0]

    def act(proprio: np.ndarray, particles: np.ndarray, observe) -> np.ndarray:
        t = step[0]
        step[0] += 1
        return np.stack([a[np.minimum(t + np.arange(chunk_size), len(a) - 1)] for a in acts])

    return act


def policy_actor(run) -> Actor:
    """An ACT run (core.policy.run.PolicyRun) as an actor; image variants read `observe()`."""
    import torch

    cfg, dev = run.config, run.device

    def act(proprio: np.ndarray, particles: np.ndarray, observe) -> np.ndarray:
        inp = {"proprio": torch.as_tensor(np.asarray(proprio, np.float32), device=dev)}
        if cfg.variant == "particles":
            p = particles if particles.shape[1] == cfg.n_particles else None
            if p is None:
                p = np.stack([resample_particles(f[None], cfg.n_particles)[0] for f in particles])
            inp["particles"] = torch.as_tensor(np.asarray(p, np.float32), device=dev)
        else:
            views = observe()
            inp["images"] = torch.as_tensor(views["images"], device=dev)
            if cfg.uses_depth:
                inp["depth"] = torch.as_tensor(views["depth"].astype(np.float32), device=dev)
        with torch.no_grad():
            return run.policy.predict(**inp).float().cpu().numpy()

    return act


def wrist_renderer(config, params: Sequence) -> Callable:
    """observe(sim) for image policies: the wrist cameras rendered from the twin's state with
    core.synth's renderer (needs open3d; its wrist mount and 80 degree field of view) straight
    at the policy's input size, RGB and depth (mm) with the generator's sensor noise."""
    from core.data.wrist_depth import metres_to_mm
    from core.synth.render import render_views, rope_scene_mesh, table_mesh
    from core.synth.wrist import gripper_meshes, wrist_cameras

    table = table_mesh()
    rng = np.random.default_rng(0)

    def observe(sim) -> dict[str, np.ndarray]:
        parts, cmd = sim.particles_all(), sim.gripper_commands()
        images, depth = [], []
        for w, p in enumerate(params):
            poses = np.concatenate([cmd[w, :, :3], cmd[w, :, 3:7]], axis=1)
            scene = [
                table,
                rope_scene_mesh(parts[w], p.radius, p.colour, sides=8),
                *gripper_meshes(poses, cmd[w, :, 7]),
            ]
            cams = wrist_cameras(poses, config.image_width, config.image_height)
            views = render_views(scene, cams, rng, rgb_only=not config.uses_depth)
            images.append(np.stack([views[c][0] for c in config.cameras]))
            depth.append(np.stack([metres_to_mm(views[c][1]) for c in config.cameras]))
        return {"images": np.stack(images), "depth": np.stack(depth)}

    return observe


def closed_loop(
    actor: Actor,
    demos: Sequence[DemoArrays],
    chunk_size: int,
    device: str = "cpu",
    renderer: Callable | None = None,
    settle_seconds: float = 0.5,
    progress: bool = False,
) -> list[ClosedLoopDemo]:
    """Roll `actor` closed-loop in the twin from every demo's start (one world per demo)."""
    from core.data.rope_params import RopeParams
    from core.policy.ensembling import TemporalEnsembler
    from core.sim.rope import RopeSim

    for d in demos:
        if d.start_particles is None or d.rope_params is None or d.particles is None:
            raise ValueError(
                f"demo {d.demo_id}: closed-loop needs its start rope, rope parameters and "
                "playback particles (policy-arrays writes them; re-export the NPZ)"
            )
    params = [RopeParams.from_dict(d.rope_params) for d in demos]
    n = {len(d.start_particles) for d in demos}
    starts = [d.start_particles for d in demos]
    if len(n) > 1:  # one model needs one point count: resample to the largest
        m = max(n)
        starts = [resample_particles(np.asarray(s)[None], m)[0] for s in starts]
    sim = RopeSim(np.stack(starts), params, device=device)
    first = np.stack([d.poses[0] for d in demos]).astype(np.float64)
    first_open = first.copy()
    first_open[:, [7, 15]] = np.maximum(first_open[:, [7, 15]], 1.0)
    sim.set_grippers(first_open)  # as a playback: grippers open, the rope settles, then frame 0
    if settle_seconds > 0:
        sim.settle(settle_seconds)
    sim.set_grippers(first)
    lengths = np.array([d.n_frames for d in demos])
    ens = [TemporalEnsembler(chunk_size) for _ in demos]
    parts = sim.particles_all()
    start_crossings = [count_crossings(p) for p in parts]
    final = [parts[w].copy() for w in range(len(demos))]
    proprio = first.copy()
    executed = []
    observe = (lambda: renderer(sim)) if renderer is not None else _no_views
    steps = range(int(lengths.max()) - 1)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc="closed loop", unit="frame")
    for t in steps:
        chunks = np.asarray(actor(proprio, parts, observe), dtype=np.float64)
        action = np.stack([executable(e.update(c)) for e, c in zip(ens, chunks, strict=True)])
        done = t >= lengths - 1  # finished demos hold their last command
        action[done] = proprio[done]
        sim.step(action)
        executed.append(action)
        parts = sim.particles_all()
        if not np.isfinite(parts).all():
            bad = np.flatnonzero(~np.isfinite(parts).all(axis=(1, 2))).tolist()
            raise RuntimeError(f"closed loop: simulation diverged at frame {t + 1} (ropes {bad})")
        for w in np.flatnonzero(t + 1 == lengths - 1):
            final[w] = parts[w].copy()
        proprio = action
    out = []
    for w, d in enumerate(demos):
        human = np.asarray(d.particles[-1], dtype=np.float64)
        mine = final[w]
        if mine.shape != human.shape:
            mine = resample_particles(mine[None], human.shape[0])[0]
        dist = float(np.linalg.norm(mine - human, axis=1).mean() * 1e3)
        out.append(
            ClosedLoopDemo(
                d.demo_id,
                int(lengths[w] - 1),
                start_crossings[w],
                count_crossings(final[w]),
                count_crossings(human),
                dist,
                final[w],
                np.asarray([a[w] for a in executed[: lengths[w] - 1]]).reshape(-1, 16),
            )
        )
    return out


def _no_views() -> dict:
    raise ValueError("this actor asked for wrist views but no renderer was given")


def summarise(results: Sequence[ClosedLoopDemo]) -> dict[str, Any]:
    """Knot-undone rate and final distance to the human over demos (JSON-ready)."""
    undone = np.array([r.knot_undone for r in results], dtype=float)
    human = np.array([r.human_crossings_end == 0 for r in results], dtype=float)
    dist = np.array([r.final_distance_mm for r in results])
    return {
        "n_demos": len(results),
        "knot_undone_rate": float(undone.mean()),
        "human_knot_undone_rate": float(human.mean()),
        "final_distance_to_human_mm": {
            "mean": float(dist.mean()),
            "std": float(dist.std()),
            "median": float(np.median(dist)),
        },
        "crossing_counter": "core.policy.rollout.count_crossings (top-down 2D segment test)",
        "per_demo": [r.to_dict() for r in results],
    }


def evaluate_closed_loop(
    run_dir,
    source,
    split: str = "test",
    device: str = "cpu",
    sim_device: str | None = None,
    human: bool = True,
    write: bool = True,
    progress: bool = False,
) -> dict[str, Any]:
    """Closed-loop metrics of a run over a split (dataset folder or NPZ); with `human`, the
    human's own actions through the same loop beside them. Writes closed_loop.json."""
    from pathlib import Path

    from core.data.atomic import atomic_write_json
    from core.policy.dataset import load_demo_arrays, load_npz
    from core.policy.run import load_run

    run = load_run(run_dir, device=device)
    cfg = run.config
    src = Path(source)
    if src.suffix == ".npz":
        demos = load_npz(src, [split], cameras=())
    else:
        demos = load_demo_arrays(src, [split], particles=True, start_states=True)
    if not demos:
        raise ValueError(f"{src}: no demos in split {split!r}")
    sim_dev = sim_device or device
    renderer = None
    if cfg.uses_images:
        params = [_params(d) for d in demos]
        renderer = wrist_renderer(cfg, params)
    res = closed_loop(
        policy_actor(run), demos, cfg.chunk_size, sim_dev, renderer, progress=progress
    )
    out: dict[str, Any] = {
        "run": str(run_dir),
        "variant": cfg.variant,
        "split": split,
        "sim_device": sim_dev,
        **summarise(res),
    }
    if human:
        ref = closed_loop(human_actor(demos, cfg.chunk_size), demos, cfg.chunk_size, sim_dev)
        out["human_replay"] = summarise(ref)
    if write:
        atomic_write_json(Path(run_dir) / "closed_loop.json", out)
    return out


def _params(d: DemoArrays):
    from core.data.rope_params import RopeParams

    return RopeParams.from_dict(d.rope_params)
