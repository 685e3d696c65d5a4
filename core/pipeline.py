"""The per-demo processing stage: snapshot perception, simulated playback, drift.

`process_demo` is what `ropetwin process` runs over a dataset: it writes
`derived/perception.json`, `derived/playback.npz` (with provenance) and `derived/drift.json`
(the twin vs the demo's observations) and skips work whose inputs have not changed.
`rebuild_playback` is the one route of a rebuild (the inspector's "Apply" ends in it):
perceive when the demo has no result yet, play the teleop back from the current rope, write
derived/playback.npz with provenance and return what it wrote. `playback_is_current` says
whether that file matches the latest revision. Raw inputs are never touched.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from types import EllipsisType
from typing import Any

import numpy as np

from core.data.demo import Demo
from core.data.driver import run_over_demos
from core.data.store import Dataset
from core.perception.derived import initial_particles, perception_path
from core.perception.pipeline import perceive_demo
from core.sim.derived import playback_path, write_playback
from core.sim.playback import PlaybackResult, playback


@dataclass
class ProcessSummary:
    """What `process_demo` did for one demo."""

    demo_id: str
    perceived: bool  # perception ran now (False: an existing result was kept)
    played_back: bool  # playback ran now (False: the cached one matched the revision)
    revision: int | None  # revision whose particles the playback started from
    n_frames: int
    warnings: list[str]
    drift: dict[str, Any] | None = None  # summary of derived/drift.json, when measured now

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def start_state(demo: Demo) -> tuple[np.ndarray, int | None]:
    """(particles0 (N, 3), revision): the latest revision's particles and number, else the
    derived perception's particles and None."""
    latest = demo.revisions().latest()
    if latest is not None:
        return latest.particles, latest.number
    return initial_particles(demo), None


def rope_version_of(demo: Demo, rope_version: int | None = None) -> int:
    """The rope parameter version a playback of `demo` uses: `rope_version`, else the current
    version of its rope (dataset.json)."""
    return demo.dataset.rope_version(demo.meta.rope_id) if rope_version is None else rope_version


def playback_is_current(
    demo: Demo,
    latest: int | None | EllipsisType = ...,
    rope_version: int | None = None,
    reground: bool | None = None,
) -> bool:
    """Whether derived/playback.npz exists and was made from the latest revision's particles
    with the rope's current parameter version (or `rope_version`); with `reground` given, also
    whether it was (True) or was not (False) re-grounded at the later snapshots.

    `latest` is the latest revision number when the caller has just read it (so the answer is
    about that revision); by default it is read here. A playback whose provenance does not name
    its revision is not current (it is rebuilt); one that names no rope version used the
    nominal parameters (version 0).
    """
    if not playback_path(demo).exists():
        return False
    stage = demo.provenance().get("playback")
    if not isinstance(stage, dict):
        return False
    if latest is ...:
        latest = demo.revisions().latest_number()
    params = stage.get("params") or {}
    if params.get("rope_version", 0) != rope_version_of(demo, rope_version):
        return False
    if reground is not None and bool(params.get("reground")) != reground:
        return False
    return stage.get("revision") == latest


def reground_ropes(demo: Demo, segmenter: str = "auto") -> dict[int, np.ndarray]:
    """{frame: rope (N, 3)}: the rope perceived in each later snapshot (frames >= 1), what a
    re-grounded playback re-seeds the twin from. Snapshots perception rejects, and ropes seen
    only in part (`core.sim.reground.reground_problem`), are skipped."""
    from core.fidelity.observations import load_snapshots
    from core.sim.reground import reground_problem

    snaps, _ = load_snapshots(demo, segmenter)
    length = demo.rope_params().length
    return {
        s.frame: np.asarray(s.particles, np.float64)
        for s in snaps
        if s.frame >= 1 and reground_problem(s.particles, length) is None
    }


def rebuild_playback(
    demo: Demo,
    particles0: np.ndarray | None = None,
    revision: int | None = None,
    device: str = "cpu",
    settle_seconds: float = 0.5,
    n_particles: int = 100,
    segmenter: str = "auto",
    progress: Callable[[int, int], None] | None = None,
    rope_version: int | None = None,
    reground: bool = False,
    on_frames: Callable[[PlaybackResult], None] | None = None,
) -> PlaybackResult:
    """Play the demo's teleop back and write derived/playback.npz + provenance; return it.

    `particles0` is the start (N, 3) and `revision` the revision it belongs to (recorded in the
    provenance); by default both are the demo's current state (`start_state`). A demo without a
    perception result is perceived first (`n_particles`, `segmenter`). The rope's parameters
    are its current version in the dataset, or version `rope_version`; `reground` re-seeds the
    twin at each later snapshot from the rope perceived there (`reground_ropes`). `on_frames`
    is handed the frames simulated so far while it plays (core.sim.playback's `playback`).
    """
    if not perception_path(demo).exists():
        perceive_demo(demo, n_particles=n_particles, segmenter=segmenter)
    if particles0 is None:
        particles0, revision = start_state(demo)
    version = rope_version_of(demo, rope_version)
    seeds = reground_ropes(demo, segmenter) if reground else {}
    seeds = {f: p for f, p in seeds.items() if f < demo.meta.n_frames}
    result = playback(
        particles0,
        demo.poses(),
        demo.dataset.rope_params(demo.meta.rope_id, version),
        device=device,
        settle_seconds=settle_seconds,
        progress=progress,
        reground=seeds or None,
        on_frames=on_frames,
    )
    write_playback(demo, result)
    demo.record_provenance(
        "playback",
        params={
            "device": device,
            "settle_seconds": settle_seconds,
            "rope_version": version,
            "reground": sorted(seeds) if reground else False,
        },
        revision=revision,
        n_frames=len(result),
    )
    return result


def warm_playback(dataset: Dataset, device: str = "cpu") -> int:
    """Keep a built sim warm for each rope the dataset's demos use (core.sim.playback's pool,
    at most `WARM_SIMS`), sized as its first processed demo's start state, so the first
    `rebuild_playback` of such a demo (an inspector's first Apply) needs no build. Returns
    how many sims were built; a demo that cannot be read is skipped (its rebuild says why)."""
    from core.data.errors import DemoFormatError
    from core.sim.playback import WARM_SIMS, warm_up

    shapes: dict[str, tuple[int, Any]] = {}  # rope id -> (particles, RopeParams)
    for info in dataset.list_demos():
        if len(shapes) >= WARM_SIMS:
            break
        if info.rope_id in shapes:
            continue
        demo = dataset.demo(info.id)
        try:
            if not perception_path(demo).exists():
                continue
            n = len(start_state(demo)[0])
            shapes[info.rope_id] = (n, dataset.rope_params(info.rope_id, rope_version_of(demo)))
        except (DemoFormatError, OSError, ValueError):
            continue
    return sum(warm_up(n, params, device=device) for n, params in shapes.values())


def process_demo(
    demo: Demo,
    force: bool = False,
    device: str = "cpu",
    n_particles: int = 100,
    segmenter: str = "auto",
    progress: Callable[[int, int], None] | None = None,
    with_drift: bool = True,
    rope_version: int | None = None,
    reground: bool = False,
) -> ProcessSummary:
    """Perceive (when no result exists or `force`) and play back (when stale or `force`), then
    measure the twin's drift against the demo's observations (when stale, `with_drift`).

    The playback uses the rope's current parameter version (or `rope_version`) and, with
    `reground`, re-seeds the twin at each later snapshot; a playback made otherwise is stale."""
    warnings: list[str] = []
    perceived = False
    if force or not perception_path(demo).exists():
        warnings = perceive_demo(demo, n_particles=n_particles, segmenter=segmenter)["warnings"]
        perceived = True
    played = False
    revision = demo.revisions().latest_number()
    if force or perceived or not playback_is_current(demo, revision, rope_version, reground):
        particles0, revision = start_state(demo)
        rebuild_playback(
            demo,
            particles0,
            revision,
            device=device,
            progress=progress,
            rope_version=rope_version,
            reground=reground,
        )
        played = True
    drift = None
    if with_drift:
        try:
            drift = measure_demo_drift(demo, force=force or played)
        except (ValueError, OSError) as exc:  # bad observations must not lose the playback
            warnings.append(f"drift not measured: {exc}")
    return ProcessSummary(
        demo_id=demo.id,
        perceived=perceived,
        played_back=played,
        revision=revision,
        n_frames=int(demo.poses().shape[0]),
        warnings=warnings,
        drift=drift,
    )


def measure_demo_drift(demo: Demo, force: bool = False) -> dict[str, Any] | None:
    """derived/drift.json (core.fidelity) when stale or `force`; its summary, or None when the
    demo has nothing to measure the twin against."""
    from core.fidelity.drift import drift_demo, drift_is_current, has_observations

    if not has_observations(demo) or (not force and drift_is_current(demo)):
        return None
    return drift_demo(demo)["summary"]


def _process_for_driver(
    demo: Demo, force: bool, device: str, rope_version: int | None, reground: bool
) -> dict[str, Any]:
    return process_demo(
        demo, force=force, device=device, rope_version=rope_version, reground=reground
    ).to_dict()


def process_dataset(
    path: str | os.PathLike[str] | Dataset,
    demo_ids: list[str] | None = None,
    force: bool = False,
    device: str = "cpu",
    workers: int | None = 1,
    address: str | None = None,
    progress: bool = True,
    rope_version: int | None = None,
    reground: bool = False,
):
    """Process every (or the named) demo through core.data.driver; returns {id: DemoOutcome}.

    `rope_version` picks a stored parameter version for every demo (it must exist for each
    demo's rope; default: each rope's current one); `reground` as in `process_demo`."""
    ds = path if isinstance(path, Dataset) else Dataset.open(Path(path))
    if rope_version is not None:
        for rope_id in {
            info.rope_id for info in ds.list_demos() if demo_ids is None or info.id in demo_ids
        }:
            ds.rope_params(rope_id, rope_version)  # RopeVersionError before any work
    return run_over_demos(
        ds,
        partial(
            _process_for_driver,
            force=force,
            device=device,
            rope_version=rope_version,
            reground=reground,
        ),
        demo_ids=demo_ids,
        workers=workers,
        address=address,
        progress=progress,
        desc="process",
    )
