"""Run one stage over every demo of a dataset: through Ray (local or a cluster) or in-process.

Each demo is independent, so a stage (perception, playback, ...) scales out by demo. Every
demo's result or error is collected; one failing demo never stops the others.
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.data.demo import Demo
from core.data.store import Dataset


@dataclass
class DemoOutcome:
    """What running the stage on one demo produced."""

    demo_id: str
    ok: bool
    result: Any = None
    error: str | None = None  # "ExceptionType: message"
    traceback: str | None = None
    seconds: float = 0.0


def _run_one(dataset_path: str, demo_id: str, fn: Callable[[Demo], Any]) -> DemoOutcome:
    start = time.perf_counter()
    try:
        demo = Dataset.open(dataset_path).demo(demo_id)
        result = fn(demo)
        return DemoOutcome(demo_id, True, result, seconds=time.perf_counter() - start)
    except Exception as exc:  # collected per demo, by design
        return DemoOutcome(
            demo_id,
            False,
            error=f"{type(exc).__name__}: {exc}",
            traceback=traceback.format_exc(),
            seconds=time.perf_counter() - start,
        )


def run_over_demos(
    dataset: Dataset | str | os.PathLike[str],
    fn: Callable[[Demo], Any],
    demo_ids: Iterable[str] | None = None,
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    desc: str = "demos",
) -> dict[str, DemoOutcome]:
    """Apply `fn(demo)` to each demo and return {demo_id: DemoOutcome} in input order.

    workers == 1 (and no address) runs in this process. Otherwise Ray runs one task per demo:
    a local Ray instance with num_cpus=workers (default: all cores) unless `address` joins an
    existing cluster ("auto" or "ray://host:10001"). `fn` must be picklable (cloudpickle).
    On a cluster every node needs ropetwin installed and the dataset at the same path (a
    shared filesystem): tasks receive the dataset path and a demo id, never the data.
    """
    from tqdm import tqdm

    ds = dataset if isinstance(dataset, Dataset) else Dataset.open(dataset)
    ids = list(demo_ids) if demo_ids is not None else ds.demo_ids()
    for demo_id in ids:
        ds.demo(demo_id)  # fail fast on unknown / unsafe ids, before any work starts
    path = str(Path(ds.path).resolve())
    outcomes: dict[str, DemoOutcome] = {}
    bar = tqdm(total=len(ids), desc=desc, disable=not progress, unit="demo")
    if address is None and (workers == 1 or len(ids) <= 1 and workers is None):
        for demo_id in ids:
            outcomes[demo_id] = _run_one(path, demo_id, fn)
            bar.update(1)
        bar.close()
        return outcomes

    import ray

    started_here = False
    if not ray.is_initialized():
        if address is not None:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(
                num_cpus=workers or os.cpu_count() or 1,
                include_dashboard=False,
                log_to_driver=False,
                configure_logging=False,
            )
        started_here = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_run_one)
        pending = {remote.remote(path, demo_id, fn): demo_id for demo_id in ids}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                demo_id = pending.pop(ref)
                try:
                    outcomes[demo_id] = ray.get(ref)
                except Exception as exc:  # worker died, or fn could not be unpickled
                    outcomes[demo_id] = DemoOutcome(
                        demo_id,
                        False,
                        error=f"{type(exc).__name__}: {exc}",
                        traceback=traceback.format_exc(),
                    )
                bar.update(1)
    finally:
        bar.close()
        if started_here:
            ray.shutdown()
    return {demo_id: outcomes[demo_id] for demo_id in ids}


def summarize(outcomes: dict[str, DemoOutcome]) -> str:
    """One line per failed demo plus a count, for CLI output."""
    failed = [o for o in outcomes.values() if not o.ok]
    lines = [f"{len(outcomes) - len(failed)}/{len(outcomes)} demos ok"]
    lines += [f"  {o.demo_id}: {o.error}" for o in failed]
    return "\n".join(lines)
