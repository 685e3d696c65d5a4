"""The per-demo processing stage: snapshot perception, simulated playback, drift.

`process_demo` is what both `ropetwin process` and the inspector's "Apply" rely on: it writes
`derived/perception.json`, `derived/playback.npz` (with provenance) and `derived/drift.json`
(the twin vs the demo's observations) and skips work whose inputs have not changed. Raw inputs
are never touched.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from core.data.store import Dataset, Demo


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


def perceive_demo(demo: Demo, n_particles: int = 100, segmenter: str = "auto") -> list[str]:
    """Run perception on the demo's snapshot into derived/perception.json; return its warnings."""
    from core.perception import perceive

    result = perceive(demo.snapshot_dir, n_particles=n_particles, segmenter=segmenter)
    result.to_json(demo.derived_dir / "perception.json")
    demo.write_perception_summary(result)  # the demo list reads this, not the 0.5 MB result
    demo.record_provenance(
        "perception", params={"n_particles": n_particles, "segmenter": segmenter}
    )
    return list(result.diagnostics.warnings)


def playback_demo(
    demo: Demo, device: str = "cpu", settle_seconds: float = 0.5, progress=None
) -> int | None:
    """Replay the demo's teleop on its current initial state (latest revision, else perception)."""
    from core.sim.playback import playback

    revision = demo.revisions().latest_number()
    particles0 = demo.current_particles0()
    result = playback(
        particles0,
        demo.poses(),
        demo.rope_params(),
        device=device,
        settle_seconds=settle_seconds,
        progress=progress,
    )
    result.save(demo.derived_dir / "playback.npz")
    demo.record_provenance(
        "playback",
        params={"device": device, "settle_seconds": settle_seconds},
        revision=revision,
        n_frames=len(result),
    )
    return revision


def playback_is_current(demo: Demo) -> bool:
    """Whether derived/playback.npz was made from the demo's latest revision."""
    if not (demo.derived_dir / "playback.npz").exists():
        return False
    stage = demo.provenance().get("playback")
    if not isinstance(stage, dict):
        return False
    return stage.get("revision") == demo.revisions().latest_number()


def process_demo(
    demo: Demo,
    force: bool = False,
    device: str = "cpu",
    n_particles: int = 100,
    segmenter: str = "auto",
    progress=None,
    with_drift: bool = True,
) -> ProcessSummary:
    """Perceive (when no result exists or `force`) and play back (when stale or `force`), then
    measure the twin's drift against the demo's observations (when stale, `with_drift`)."""
    warnings: list[str] = []
    perceived = False
    if force or not (demo.derived_dir / "perception.json").exists():
        warnings = perceive_demo(demo, n_particles=n_particles, segmenter=segmenter)
        perceived = True
    played = False
    revision = demo.revisions().latest_number()
    if force or perceived or not playback_is_current(demo):
        revision = playback_demo(demo, device=device, progress=progress)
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


def _process_for_driver(demo: Demo, force: bool, device: str) -> dict[str, Any]:
    return process_demo(demo, force=force, device=device).to_dict()


def process_dataset(
    path: str | os.PathLike[str] | Dataset,
    demo_ids: list[str] | None = None,
    force: bool = False,
    device: str = "cpu",
    workers: int | None = 1,
    address: str | None = None,
    progress: bool = True,
):
    """Process every (or the named) demo through core.data.driver; returns {id: DemoOutcome}."""
    from functools import partial

    from core.data.driver import run_over_demos

    ds = path if isinstance(path, Dataset) else Dataset.open(Path(path))
    return run_over_demos(
        ds,
        partial(_process_for_driver, force=force, device=device),
        demo_ids=demo_ids,
        workers=workers,
        address=address,
        progress=progress,
        desc="process",
    )
