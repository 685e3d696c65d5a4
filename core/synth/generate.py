"""Synthetic teleoperation dataset: knot layouts settled in the world sim, RGB-D snapshots,
a scripted bimanual operator executed on the world rope, wrist-camera streams, ground truth.

Every demo is written through `core.data.store.Dataset.add_demo` in exactly the form a real
capture takes (snapshot folder, 30 Hz teleop + the raw 100 Hz recording, wrist mp4s), with
`ground_truth/` beside it. Each demo's randomness comes from its own seed derived from the
dataset seed and its index, so the result does not depend on the number of workers.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Collection
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

ROPE_IDS = ("rope_a", "rope_b", "rope_c", "rope_d")
HELD_OUT_ROPE = "rope_d"  # the stiffest rope: the whole test split
KINDS = ("overhand", "loop", "figure_eight", "s_curve")


@dataclass(frozen=True)
class SynthPreset:
    """How big a synthetic dataset is and how each demo is rendered and recorded."""

    name: str
    n_train: int
    n_val: int
    n_test: int
    snapshot_size: tuple[int, int] = (640, 480)  # width, height of each snapshot view
    n_views: int = 4
    wrist_size: tuple[int, int] = (224, 224)
    wrist_depth: bool = True  # render the wrist cameras' depth too (wrist/<cam>_depth/ PNGs)
    duration_scale: float = 1.0  # < 1 makes the operator faster (shorter demos)
    max_duration: float | None = None  # [s] cut the recording
    world_particles: int | None = None  # world rope nodes (default: 4x the twin's segments + 1)
    settle_seconds: float = 1.0
    world_model: str = "vbd"  # "vbd": Newton's cable; "twin": core.sim's own model (checks)
    world_params: str = "drawn"  # "drawn": hidden per-rope parameters; "nominal": catalogue
    world_bending: str = "solver"  # "calibrated": the cable bends as its parameters say

    @property
    def n_demos(self) -> int:
        return self.n_train + self.n_val + self.n_test


PRESETS: dict[str, SynthPreset] = {
    # 8 demos over the 4 ropes (2 each); ~4-5 s demos so it runs in minutes on 2 cores
    "sample": SynthPreset("sample", 5, 1, 2, duration_scale=0.85, max_duration=5.5),
    # the paper's dataset: 96 demos, 64 train / 15 val / 17 test, test all on rope_d
    "paper": SynthPreset("paper", 64, 15, 17),
}


@dataclass(frozen=True)
class DemoSpec:
    """What one demo will be: id, rope, split, knot kind and its own seed."""

    demo_id: str
    rope_id: str
    split: str
    kind: str
    seed: int
    index: int
    dataset_seed: int = 0  # the rope's hidden world parameters come from it (`rope_rng`)


def get_preset(name: str | SynthPreset, **overrides: Any) -> SynthPreset:
    """A preset by name ("sample" | "paper"), with fields overridden (e.g. wrist_size)."""
    if isinstance(name, SynthPreset):
        preset = name
    else:
        if name not in PRESETS:
            raise ValueError(f"unknown synth preset {name!r}; choose one of {sorted(PRESETS)}")
        preset = PRESETS[name]
    return replace(preset, **overrides) if overrides else preset


def plan_dataset(preset: SynthPreset, seed: int = 0) -> list[DemoSpec]:
    """The demo list: test demos all on the held-out rope, train/val spread over the others.

    Knot kinds cycle per rope so every rope sees every kind; seeds come from one SeedSequence.
    """
    others = [r for r in ROPE_IDS if r != HELD_OUT_ROPE]
    rows: list[tuple[str, str]] = []  # (rope, split)
    for k in range(preset.n_train + preset.n_val):
        rows.append((others[k % len(others)], "train" if k < preset.n_train else "val"))
    rows.extend((HELD_OUT_ROPE, "test") for _ in range(preset.n_test))
    seeds = np.random.SeedSequence(seed).spawn(len(rows))
    per_rope: dict[str, int] = {}
    specs = []
    for i, ((rope, split), ss) in enumerate(zip(rows, seeds, strict=True)):
        j = per_rope.get(rope, 0)
        per_rope[rope] = j + 1
        kind = KINDS[(j + ROPE_IDS.index(rope)) % len(KINDS)]
        demo_seed = int(ss.generate_state(1)[0])
        specs.append(DemoSpec(f"synth_{i:04d}", rope, split, kind, demo_seed, i, seed))
    return specs


def rope_rng(dataset_seed: int, rope_id: str) -> np.random.Generator:
    """The generator of one rope's hidden world parameters: every demo of a rope shares them."""
    return np.random.default_rng([int(dataset_seed), 7919, ROPE_IDS.index(rope_id)])


def generate_demo(
    dataset_path: str | os.PathLike[str], spec: DemoSpec, preset: SynthPreset, overwrite: bool
) -> dict[str, Any]:
    """Make one demo and write it into the dataset; returns a short summary."""
    with tempfile.TemporaryDirectory(prefix="ropetwin-synth-") as tmp:
        return _generate_demo(dataset_path, spec, preset, overwrite, Path(tmp))


def _generate_demo(
    dataset_path: str | os.PathLike[str],
    spec: DemoSpec,
    preset: SynthPreset,
    overwrite: bool,
    tmp: Path,
) -> dict[str, Any]:
    import time

    from core.data.polyline import resample_polyline
    from core.data.rope_params import ROPE_PRESETS
    from core.data.store import Dataset
    from core.data.teleop import import_teleop
    from core.data.wrist_depth import metres_to_mm
    from core.sim.kernels import quiet_warp
    from core.synth.knots import KnotLayout, find_crossings, same_topology
    from core.synth.operator import script_demo
    from core.synth.render import default_wrist_cameras, snapshot_views, table_mesh
    from core.synth.world import (
        DemoWorld,
        execute,
        grasp_events,
        later_snapshot_frames,
        make_settled_layout,
        world_params,
    )
    from core.synth.wrist import gripper_meshes, render_wrist_streams, wrist_calibration

    quiet_warp()

    start = time.perf_counter()
    ds = Dataset.open(dataset_path)
    if spec.demo_id in ds and not overwrite:
        return {"demo_id": spec.demo_id, "skipped": True, "seconds": 0.0}
    rng = np.random.default_rng(spec.seed)
    twin = ROPE_PRESETS[spec.rope_id]
    pw = world_params(
        twin,
        preset.world_particles,
        rng=rope_rng(spec.dataset_seed, spec.rope_id) if preset.world_params == "drawn" else None,
        model=preset.world_model,
        bending=preset.world_bending,
    )
    timings: dict[str, float] = {}
    tick = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal tick
        now = time.perf_counter()
        timings[name] = round(timings.get(name, 0.0) + now - tick, 3)
        tick = now

    world = DemoWorld(pw)  # built once per demo, reset for each layout and the playback
    redrawn = 0
    while True:  # a layout whose topology changes before frame 0 is redrawn (twice at most)
        settled = make_settled_layout(
            spec.kind, pw, rng, seconds=preset.settle_seconds, world=world
        )
        lap("settle")
        seen = KnotLayout(spec.kind, settled.particles, settled.crossings, pw.radius)
        op = script_demo(
            seen, rng, duration_scale=preset.duration_scale, max_duration=preset.max_duration
        )
        # the rig's 100 Hz recording goes through core.data's importer like a real capture
        raw = tmp / "teleop_raw.npz"
        np.savez(raw, t=op.t, poses=op.poses)
        t30, poses30 = import_teleop(raw, fps=ds.fps)
        lap("operator")
        res = execute(settled.particles, poses30, pw, world=world)
        lap("world_playback")
        truth0 = np.asarray(res.particles[0], dtype=np.float64)
        crossings = find_crossings(truth0)
        if same_topology(settled.crossings, crossings):
            break
        redrawn += 1
        if redrawn > 2:
            raise RuntimeError(f"{spec.demo_id}: rope keeps changing topology before frame 0")
    # snapshot before the grasp: 4 hand-held wrist-camera views around the rope
    table = table_mesh()
    centre = np.r_[truth0[:, :2].mean(axis=0), 0.0]
    w, h = preset.snapshot_size
    cams = default_wrist_cameras(preset.n_views, w, h, center=centre, rng=rng, jitter=0.01)
    grippers0 = gripper_meshes(res.gripper_poses[0], res.openness[0])
    snap = snapshot_views(truth0, pw.radius, pw.colour, cams, rng, grippers0, table)
    lap("snapshot_render")
    ww, wh = preset.wrist_size
    wrist_depth: dict[str, np.ndarray] | None = {} if preset.wrist_depth else None
    wrist = render_wrist_streams(
        res.particles,
        res.gripper_poses,
        res.openness,
        pw.radius,
        pw.colour,
        rng,
        ww,
        wh,
        table,
        depth_out=wrist_depth,
        depth_rng=np.random.default_rng([spec.seed, 1]),
    )
    lap("wrist_render")
    events = grasp_events(res.grasped, t30, res.particles, poses30)
    later = {}  # snapshots rendered from the world after each macro action (each release)
    for f in later_snapshot_frames(events, len(poses30)):
        rope_f = np.asarray(res.particles[f], dtype=np.float64)
        centre_f = np.r_[rope_f[:, :2].mean(axis=0), 0.0]
        cams_f = default_wrist_cameras(preset.n_views, w, h, center=centre_f, rng=rng, jitter=0.01)
        grippers_f = gripper_meshes(res.gripper_poses[f], res.openness[f])
        later[f] = snapshot_views(rope_f, pw.radius, pw.colour, cams_f, rng, grippers_f, table)
    lap("later_snapshots")
    ground_truth = {
        "centerline": truth0.astype(np.float32),
        "particles100": resample_polyline(truth0, twin.n_particles).astype(np.float32),
        "crossings": [c.to_dict() for c in crossings],
        "world_particles": np.asarray(res.particles, dtype=np.float32),
        "grasp_events": events,
        "layout": {
            "kind": spec.kind,
            "design_crossings": [c.to_dict() for c in settled.layout.crossings],
            "params": settled.layout.params,
            "settle_attempts": settled.attempts,
            "redrawn_after_frame0_check": redrawn,
            "rejected": settled.rejected,
        },
        "operator": {
            "grasps": op.plan["grasps"],
            "arms": op.plan["arms"],
            "phases": op.plan["phases"],
            "missed_attempt": op.plan.get("missed_attempt"),
            "rig_rate_hz": 100.0,
        },
        "world_rope": pw.to_dict(),
    }
    ds.add_demo(
        spec.demo_id,
        spec.rope_id,
        spec.split,
        source="synthetic",
        poses=poses30,
        t=t30,
        snapshot=snap,
        wrist=wrist,
        ground_truth=ground_truth,
        teleop_raw=raw,
        wrist_cameras=wrist_calibration(ww, wh),
        wrist_depth=None
        if wrist_depth is None
        else {cam: metres_to_mm(d) for cam, d in wrist_depth.items()},
        later_snapshots=later,
        meta={
            "knot": spec.kind,
            "n_crossings": len(crossings),
            "seed": spec.seed,
            "world_particles": int(res.particles.shape[1]),
            "world_model": pw.model,
            "later_snapshots": sorted(later),
            "generator": "core.synth",
        },
        overwrite=overwrite,
    )
    lap("write")
    return {
        "demo_id": spec.demo_id,
        "skipped": False,
        "kind": spec.kind,
        "rope_id": spec.rope_id,
        "n_frames": int(len(poses30)),
        "n_crossings": len(crossings),
        "grasps": sum(e["type"] == "grasp" for e in events),
        "seconds": time.perf_counter() - start,
        "timings": timings,
    }


def _start_method() -> str:
    """ "fork" while this process has not started warp/open3d (not fork-safe), else "spawn".

    Forking also works when the main module cannot be re-imported (e.g. `python -m app`).
    """
    import sys

    heavy = ("warp", "open3d", "newton", "torch")
    if sys.platform.startswith("linux") and not any(m in sys.modules for m in heavy):
        return "fork"
    return "spawn"


def _worker(args: tuple[str, dict[str, Any], dict[str, Any], bool]) -> dict[str, Any]:
    path, spec, preset, overwrite = args
    p = dict(preset)
    p["snapshot_size"] = tuple(p["snapshot_size"])
    p["wrist_size"] = tuple(p["wrist_size"])
    return generate_demo(path, DemoSpec(**spec), SynthPreset(**p), overwrite)


def generate_dataset(
    out: str | os.PathLike[str],
    preset: str | SynthPreset = "sample",
    workers: int = 1,
    seed: int = 0,
    overwrite: bool = False,
    progress: bool = True,
    n_demos: int | None = None,
    on_demo: Callable[[dict[str, Any]], None] | None = None,
    only: Collection[str] | None = None,
    **overrides: Any,
):
    """Generate a synthetic dataset into `out` (created if missing); returns the Dataset.

    Demos already present are kept unless `overwrite`. `n_demos` makes only the first n of
    the preset's plan, `only` the demos of the plan with these ids; `overrides` change preset
    fields (e.g. `wrist_size=(64, 64)`).
    """
    from tqdm import tqdm

    from core.data.rope_params import ROPE_PRESETS
    from core.data.store import Dataset

    p = get_preset(preset, **overrides)
    specs = plan_dataset(p, seed)
    if n_demos is not None:
        if n_demos < 1:
            raise ValueError(f"n_demos must be >= 1, got {n_demos}")
        specs = specs[:n_demos]
    if only is not None:
        specs = [s for s in specs if s.demo_id in set(only)]
    ds = Dataset.create(
        out,
        name=Path(out).name,
        ropes={r: ROPE_PRESETS[r] for r in ROPE_IDS},
        exist_ok=True,
    )
    path = str(Path(ds.path).resolve())
    todo = [s for s in specs if overwrite or s.demo_id not in ds]
    bar = tqdm(
        total=len(specs),
        initial=len(specs) - len(todo),
        desc="synth",
        unit="demo",
        disable=not progress,
    )
    results = []
    failures = []
    args = [(path, asdict(s), asdict(p), overwrite) for s in todo]
    if workers <= 1 or len(todo) <= 1:
        for a in args:
            try:
                r = _worker(a)
            except Exception as exc:  # keep going: one bad demo must not lose the others
                failures.append((a[1]["demo_id"], exc))
                r = None
            bar.update(1)
            if r is not None:
                results.append(r)
                if on_demo:
                    on_demo(r)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = mp.get_context(_start_method())
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futs = {pool.submit(_worker, a): a[1]["demo_id"] for a in args}
            for fut in as_completed(futs):
                try:
                    r = fut.result()
                    results.append(r)
                    if on_demo:
                        on_demo(r)
                except Exception as exc:
                    failures.append((futs[fut], exc))
                bar.update(1)
    bar.close()
    if failures:
        msg = "; ".join(f"{d}: {type(e).__name__}: {e}" for d, e in failures)
        raise RuntimeError(f"{len(failures)} synthetic demo(s) failed: {msg}")
    ds.reload()
    return ds
