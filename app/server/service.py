"""The inspector's service over one dataset: demos, skeletons, corrections, playbacks, review,
runs, export, and every background job (`start_job`).

Both front ends (REST and the viser tabs of app.ui) go through this one object, so an edit made
in one is announced to the other: every change is published as an `Event` to the listeners.
It never imports app.ui or viser. It calls core only through its public functions
(core.annotate `apply_edits`, core.pipeline `rebuild_playback` / `playback_is_current`, the
derived readers of core.perception and core.sim, core.export, core.policy `load_run`).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from cachetools import LRUCache

from app.server.events import BadRequestError, Event, NotFoundError
from app.server.fidelity import FidelityService
from app.server.jobs import Job, JobRunner, ProgressFn
from app.server.live import LiveSim
from app.server.streaming import PartialGate, PartialPlayback
from core.annotate.apply import apply_edits
from core.annotate.edit import EditableSkeleton, EditError
from core.data.conventions import is_valid_name
from core.data.jsonable import to_jsonable
from core.perception.derived import initial_particles, perception_summary, read_perception
from core.pipeline import playback_is_current, warm_playback
from core.pipeline import rebuild_playback as pipeline_rebuild
from core.sim.derived import read_playback
from core.sim.playback import playback

REVIEW_STATES = ("unreviewed", "reviewed", "rejected")
SERIES_CACHE_BYTES = 256 * 2**20
"""Memory for chunk series kept in the service: a 1,800-frame demo's series is ~2.3 MB (k=20),
a 150-frame one ~0.2 MB, so about 100 long or 1,000 short (run, demo, inputs) series."""
RAW = -1  # "revision" number that means the raw perception result


class BadExportPathError(BadRequestError):
    """An export folder outside the export root, or no folder at all (REST -> 400 bad_path)."""


class ExportExistsError(BadRequestError):
    """The export folder exists and overwriting it was not asked for (REST -> 409)."""


@dataclass
class SkeletonView:
    """A skeleton as shown/edited: which revision it comes from (None = perception)."""

    demo_id: str
    revision: int | None
    skeleton: EditableSkeleton
    particles: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {
            "demo_id": self.demo_id,
            "revision": self.revision,
            "nodes": np.round(self.skeleton.nodes, 6).tolist(),
            "crossings": self.skeleton.to_arclength(),
            "particles": np.round(np.asarray(self.particles, dtype=float), 6).tolist(),
        }


def validate_demo_id(demo_id: str) -> str:
    """Reject ids that could leave the dataset folder (path traversal) or are not ids at all."""
    from core.data.conventions import validate_demo_id as core_validate

    try:
        return core_validate(demo_id)
    except ValueError as exc:
        raise BadRequestError(str(exc)) from None


def _rev_number(rev: Any) -> int:
    return int(rev.number)


def _series_bytes(series: Any) -> int:
    return max(int(getattr(series, "nbytes", 1)), 1)


class InspectorService(FidelityService):
    """Thread-safe operations on one dataset folder, with change events and background jobs."""

    def __init__(
        self,
        dataset_path: str | Path,
        jobs: JobRunner | None = None,
        export_root: str | Path | None = None,
    ) -> None:
        from core.data.store import Dataset

        self.path = Path(dataset_path)
        # Exports (the Export panel's and REST's alike) may only be written inside this folder;
        # None: anywhere (a script's service). app.launch sets `exports/` beside the dataset.
        self.export_root = None if export_root is None else Path(export_root)
        self.dataset = Dataset.open(self.path)
        self.jobs = jobs or JobRunner()
        self._listeners: list[Callable[[Event], None]] = []
        self._lock = threading.RLock()
        self._demo_locks: dict[str, threading.Lock] = {}
        self._playbacks: dict[tuple[str, int | None], Any] = {}
        # demo -> the latest revision its running rebuild-of-the-latest job will simulate
        # (asking again for that revision joins the job instead of running it once more)
        self._covered: dict[str, int | None] = {}
        self._summaries: dict[str, dict[str, Any]] = {}
        self._runs: dict[str, tuple[str, Any]] = {}  # name -> (weights key, PolicyRun)
        # (run, weights key, demo, inputs key) -> ChunkSeries, least recently used out first
        self.series_cache: LRUCache = LRUCache(SERIES_CACHE_BYTES, getsizeof=_series_bytes)

    # ------------------------------------------------------------------ events
    def add_listener(self, fn: Callable[[Event], None]) -> None:
        with self._lock:
            self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[Event], None]) -> None:
        with self._lock:
            if fn in self._listeners:
                self._listeners.remove(fn)

    def publish(self, event: Event) -> None:
        with self._lock:
            listeners = list(self._listeners)
        for fn in listeners:
            try:
                fn(event)
            except Exception:  # one closed tab must not break the others
                import traceback

                traceback.print_exc()

    def splits(self) -> list[str]:
        """The dataset's split names, sorted."""
        return sorted(self.dataset.splits)

    def code_version(self) -> str:
        from core.data.provenance import code_version

        return code_version()

    # ------------------------------------------------------------------ jobs
    def start_job(
        self, kind: str, key: str, work: Callable[[ProgressFn], Any], rerun: bool = False
    ) -> Job:
        """The one way background work starts (rebuilds, chunk series, rollouts, training,
        exports, recordings): a job on the shared runner, so every tab sees its progress."""
        return self.jobs.submit(kind, key, work, rerun=rerun)

    def add_job_listener(self, fn: Callable[[Job], None]) -> None:
        self.jobs.add_listener(fn)

    def remove_job_listener(self, fn: Callable[[Job], None]) -> None:
        self.jobs.remove_listener(fn)

    def job(self, job_id: int) -> Job | None:
        return self.jobs.get(job_id)

    # ------------------------------------------------------------------ demos
    def demo(self, demo_id: str) -> Any:
        from core.data.store import DemoNotFoundError

        validate_demo_id(demo_id)
        try:
            return self.dataset.demo(demo_id)
        except DemoNotFoundError as exc:
            raise NotFoundError(f"no demo {demo_id!r} in {self.path}") from exc

    def _demo_lock(self, demo_id: str) -> threading.Lock:
        with self._lock:
            return self._demo_locks.setdefault(demo_id, threading.Lock())

    def revision_store(self, demo_id: str) -> Any:
        return self.demo(demo_id).revisions()

    def latest_revision_number(self, demo_id: str) -> int | None:
        return self.revision_store(demo_id).latest_number()

    def review(self, demo_id: str) -> dict[str, Any]:
        return self.demo(demo_id).review()

    def set_review(self, demo_id: str, state: str, by: str) -> dict[str, Any]:
        if state not in REVIEW_STATES:
            raise BadRequestError(f"review state must be one of {REVIEW_STATES}, got {state!r}")
        result = self.demo(demo_id).set_review(state, (by or "").strip() or "anonymous")
        self.publish(Event("review", demo_id, result))
        return result

    def perception(self, demo_id: str) -> Any | None:
        """The demo's derived perception result (cloud, skeleton, particles), None if none."""
        return read_perception(self.demo(demo_id))

    def initial_particles(self, demo_id: str) -> np.ndarray:
        """The rope the playback starts from: the latest revision's, else perception's."""
        return initial_particles(self.demo(demo_id))

    def perception_summary(self, demo_id: str) -> dict[str, Any]:
        """Warnings and the lowest crossing confidence (cached; perception is read once)."""
        with self._lock:
            cached = self._summaries.get(demo_id)
        if cached is not None:
            return cached
        demo = self.demo(demo_id)
        warnings: list[str] = []
        min_conf = 1.0
        n_cross = 0
        try:
            summary = perception_summary(demo)
        except Exception as exc:  # a broken derived file is itself a warning
            summary = None
            warnings.append(f"perception unreadable: {exc}")
        if summary is None and not warnings:
            warnings.append(
                f"no perception result (run `ropetwin process {self.path} --demo {demo_id}`)"
            )
        if summary is not None:
            warnings.extend(summary.warnings)
            n_cross, min_conf = summary.n_crossings, summary.min_confidence
        out = {"warnings": warnings, "min_confidence": min_conf, "n_crossings": n_cross}
        with self._lock:
            self._summaries[demo_id] = out
        return out

    def list_demos(self) -> list[dict[str, Any]]:
        """All demos, the ones with perception warnings first, worst crossing confidence first."""
        rows = []
        for info in self.dataset.list_demos():
            demo_id = info.id
            summary = self.perception_summary(demo_id)
            rows.append(
                {
                    "id": demo_id,
                    "rope": info.rope_id,
                    "split": info.split,
                    "n_frames": info.n_frames,
                    "review": self.review(demo_id)["state"],
                    "revision": self.latest_revision_number(demo_id),
                    "warnings": summary["warnings"],
                    "min_confidence": summary["min_confidence"],
                    "n_crossings": summary["n_crossings"],
                }
            )
        rows.sort(key=lambda r: (0 if r["warnings"] else 1, r["min_confidence"], r["id"]))
        return rows

    def demo_detail(self, demo_id: str) -> dict[str, Any]:
        demo = self.demo(demo_id)
        meta = demo.meta
        summary = self.perception_summary(demo_id)
        store = self.revision_store(demo_id)
        latest = store.latest()
        return {
            "id": demo_id,
            "rope": meta.rope_id,
            "split": meta.split,
            "fps": meta.fps,
            "n_frames": meta.n_frames,
            "source": meta.source,
            "review": self.review(demo_id),
            "revision": None if latest is None else _rev_number(latest),
            "n_revisions": len(store.list()),
            "warnings": summary["warnings"],
            "min_confidence": summary["min_confidence"],
            "n_crossings": summary["n_crossings"],
            "rope_params": demo.rope_params().to_dict(),
        }

    # ------------------------------------------------------------------ skeletons
    def skeleton(self, demo_id: str, revision: int | None = None) -> SkeletonView:
        """The skeleton of a revision (latest when None; perception when there is none).

        `revision=RAW` (-1) is the raw perception result even when revisions exist.
        """
        demo = self.demo(demo_id)
        store = self.revision_store(demo_id)
        if revision == RAW:
            rev = None
        elif revision is None:
            rev = store.latest()
        else:
            rev = self._get_revision(store, demo_id, revision)
        if rev is not None:
            skel = EditableSkeleton.from_arclength(rev.skeleton, list(rev.crossings))
            return SkeletonView(demo_id, rev.number, skel, np.asarray(rev.particles))
        res = read_perception(demo)
        if res is None:
            raise NotFoundError(f"demo {demo_id!r} has no perception result and no revision")
        skel = EditableSkeleton.from_arclength(res.skeleton.nodes, res.crossings)
        return SkeletonView(demo_id, None, skel, np.asarray(res.particles))

    def _get_revision(self, store: Any, demo_id: str, n: int) -> Any:
        try:
            return store.get(int(n))
        except KeyError as exc:
            raise NotFoundError(f"demo {demo_id!r} has no revision {n}") from exc

    def revisions(self, demo_id: str) -> list[dict[str, Any]]:
        """History of corrections, oldest first (number, base, time, author, edits, code)."""
        return [
            {
                "number": rev.number,
                "base": rev.base,
                "time": rev.time,
                "author": rev.author,
                "edits": rev.edits,
                "code_version": rev.code_version,
                "n_nodes": int(len(rev.skeleton)),
                "n_crossings": len(rev.crossings),
            }
            for rev in self.revision_store(demo_id).list()
        ]

    def submit_corrections(
        self,
        demo_id: str,
        base: int | None,
        author: str,
        edits: list[dict[str, Any]],
        rebuild: bool = True,
    ) -> dict[str, Any]:
        """Apply edits on top of revision `base` and save a new revision at once.

        Raises StaleRevisionError when `base` is not the latest revision (someone else saved
        in between), EditError for an edit that does not apply (core.annotate's `apply_edits`
        does the work). Starts the playback rebuild.
        """
        if not isinstance(edits, list) or not edits:
            raise BadRequestError("'edits' must be a non-empty list")
        author = (author or "").strip() or "anonymous"
        demo = self.demo(demo_id)
        with self._demo_lock(demo_id):
            try:
                rev = apply_edits(demo, edits, author, base, code_version=self.code_version())
            except LookupError as exc:
                if type(exc) is not LookupError:  # (a KeyError is a bug, not a 404)
                    raise
                raise NotFoundError(str(exc)) from None
        number = _rev_number(rev)
        with self._lock:
            self._summaries.pop(demo_id, None)
        self.publish(Event("revision", demo_id, {"revision": number, "author": author}))
        job = self.rebuild_playback(demo_id) if rebuild else None
        return {"demo_id": demo_id, "revision": number, "job": None if job is None else job.id}

    def restore_revision(self, demo_id: str, number: int, base: int | None, author: str) -> dict:
        """Make an old revision current again by appending a copy of it (history stays)."""
        from core.data.revisions import StaleRevisionError

        author = (author or "").strip() or "anonymous"
        with self._demo_lock(demo_id):
            latest = self.latest_revision_number(demo_id)
            if base != latest:
                raise StaleRevisionError(base, latest)
            view = self.skeleton(demo_id, number)
            rev = self.revision_store(demo_id).append(
                base=base,
                author=author,
                edits=[{"op": "restore", "revision": number}],
                skeleton=view.skeleton.nodes,
                crossings=view.skeleton.to_arclength(),
                particles=view.particles,
                code_version=self.code_version(),
            )
        n = _rev_number(rev)
        self.publish(Event("revision", demo_id, {"revision": n, "author": author}))
        self.rebuild_playback(demo_id)
        return {"demo_id": demo_id, "revision": n}

    # ------------------------------------------------------------------ playbacks
    def playback(self, demo_id: str, revision: int | None = None) -> Any | None:
        """Cached playback of a revision (latest when None), or None while it is being built."""
        latest = self.latest_revision_number(demo_id)
        rev = latest if revision is None else revision
        key = (demo_id, rev)
        with self._lock:
            if key in self._playbacks:
                return self._playbacks[key]
        demo = self.demo(demo_id)
        if rev == latest and playback_is_current(demo, latest):
            pb = read_playback(demo)
            if pb is not None:
                with self._lock:
                    self._playbacks[key] = pb
                return pb
        return None

    def rebuild_playback(self, demo_id: str, revision: int | None = None) -> Job:
        """Re-run the simulated playback in the background (progress on the job).

        The latest revision's playback is the demo's derived one: core.pipeline's
        `rebuild_playback` writes it (perceiving first if the demo has no result yet); an
        older revision's (or the raw perception's) is simulated and kept in memory only.
        `revision=None` means the latest: such rebuilds coalesce (one job per demo that reruns
        only when a newer revision arrived), so a burst of corrections costs few simulations.
        While it runs, the job's `partial` is a `PartialPlayback` of the frames so far.
        """
        follow = revision is None
        key = f"playback:{demo_id}:" + ("latest" if follow else str(revision))
        if follow:
            latest = self.latest_revision_number(demo_id)
            with self._lock:
                running = self.jobs.active(key)
                if running is not None and self._covered.get(demo_id, ...) == latest:
                    return running
                self._covered[demo_id] = latest
        return self.start_job("playback", key, self._rebuild_work(demo_id, revision), follow)

    def _rebuild_work(self, demo_id: str, revision: int | None) -> Callable[[ProgressFn], Any]:
        def work(progress: ProgressFn) -> Any:
            latest = self.latest_revision_number(demo_id)
            rev = latest if revision is None else revision
            demo = self.demo(demo_id)
            total = int(demo.meta.n_frames)
            progress(0.05, f"revision {rev}: settle + playback")
            gate = PartialGate()

            def cb(done: int, total: int) -> None:
                frac = 0.1 + 0.9 * done / max(total, 1)
                progress(frac, f"revision {rev}: frame {done}/{total}")

            def frames(pb: Any) -> None:
                if gate.open():
                    part = PartialPlayback(demo_id, rev, pb, total)
                    progress(0.1 + 0.9 * part.done / max(total, 1), partial=part)

            if rev == latest:
                start = None if rev is None else self.skeleton(demo_id, rev).particles
                pb = pipeline_rebuild(demo, start, rev, progress=cb, on_frames=frames)
            else:
                view = self.skeleton(demo_id, rev)
                pb = playback(
                    view.particles, demo.poses(), demo.rope_params(), progress=cb, on_frames=frames
                )
            with self._lock:
                self._playbacks[(demo_id, rev)] = pb
                self._summaries.pop(demo_id, None)  # the rebuild may have made a perception
            # the finished playback is the last partial (the frames handed on before are views
            # of the simulation's buffers: this lets them go)
            progress(1.0, "playback ready", partial=PartialPlayback(demo_id, rev, pb, len(pb)))
            self.publish(Event("playback", demo_id, {"revision": rev}))
            return rev

        return work

    def warm_playback_sims(self) -> Job:
        """Build a sim for each rope of the dataset in the background and keep it warm
        (core.pipeline's `warm_playback`), so that the first Apply is as fast as later ones;
        the job's result is how many were built."""
        return self.start_job("warm", "warm-sims", lambda _: warm_playback(self.dataset))

    # ------------------------------------------------------------------ runs (policies)
    def runs_dir(self) -> Path:
        return self.path / "runs"

    def list_runs(self) -> list[dict[str, Any]]:
        """Runs in <dataset>/runs/ with their variant (from config.json)."""
        import json

        out = []
        root = self.runs_dir()
        if not root.is_dir():
            return out
        for d in sorted(root.iterdir()):
            cfg = d / "config.json"
            if not cfg.is_file() or not (d / "model.safetensors").is_file():
                continue
            try:
                c = json.loads(cfg.read_text())
            except (OSError, ValueError):
                continue
            variant = c.get("variant") or c.get("act", {}).get("variant")
            out.append({"name": d.name, "variant": variant, "path": str(d)})
        return out

    def load_run(self, name: str) -> Any:
        """A run's PolicyRun, loaded once per set of weights (reloaded when retrained)."""
        from core.policy.run import load_run

        path = self.run_dir(name)
        version = self.run_version(name)
        with self._lock:
            cached = self._runs.get(name)
            if cached is None or cached[0] != version:  # new, or retrained under its name
                cached = self._runs[name] = (version, load_run(path))
            return cached[1]

    def run_dir(self, name: str) -> Path:
        """The folder of run `name` (a valid name of an existing run), else Bad/NotFound."""
        if not is_valid_name(name):
            raise BadRequestError(f"invalid run name {name!r}")
        path = self.runs_dir() / name
        if not path.is_dir():
            raise NotFoundError(f"no run {name!r} in {self.runs_dir()}")
        return path

    def run_version(self, name: str) -> str:
        """Which weights a run folder holds now: core.policy.series_store's content key of
        its config.json + model.safetensors ("" if it has none)."""
        from core.policy.series_store import weights_key

        try:
            return weights_key(self.run_dir(name))
        except FileNotFoundError:
            return ""

    def run_chunk_size(self, name: str) -> int:
        """A run's own chunk length k (its config.json's ACTConfig.chunk_size; no weights read)."""
        from core.policy.configuration_act import ACTConfig

        if not is_valid_name(name):
            raise BadRequestError(f"invalid run name {name!r}")
        return int(ACTConfig.load(self.runs_dir() / name / "config.json").chunk_size)

    def chunk_series(
        self,
        run: str,
        demo_id: str,
        revision: int | None,
        focus: int | Callable[[], int] = 0,
    ) -> Job:
        """A run's chunk at every frame of a demo: from memory, else from the run folder's
        stored series (core.policy.series_store, computed when the run was trained or by
        `ropetwin series`), else computed here on the CPU from the frame `focus` outwards (a
        frame, or a callable giving the frame being viewed now), the job's `partial` holding
        the frames so far. Valid while the run's weights and the demo's inputs are unchanged
        (content keys), so a retrained run or a new revision's playback is recomputed."""
        key = f"chunks:{run}:{demo_id}:{revision}"
        return self.start_job(
            "chunks", key, lambda p: self._series(run, demo_id, revision, focus, p)
        )

    def _series(self, run: str, demo_id: str, revision: int | None, focus: Any, progress) -> Any:
        from core.policy.configuration_act import ACTConfig
        from core.policy.series import compute_series
        from core.policy.series_store import SeriesStore

        progress(0.0, f"run {run}: looking for its stored series")
        store = SeriesStore(self.run_dir(run))
        weights = store.weights_key()
        cfg = ACTConfig.load(store.run_dir / "config.json")
        inputs = self._series_inputs(cfg, demo_id, revision, progress)
        key = (run, weights, demo_id, inputs.key)
        with self._lock:
            cached = self.series_cache.get(key)
        if cached is None:
            cached = store.load(demo_id, inputs.key, weights)
        if cached is None:
            progress(0.0, f"loading run {run}")
            run_obj = self.load_run(run)

            def partial(p: Any) -> None:
                progress(p.done / len(p.chunks), f"chunk {p.done}/{len(p.chunks)}", partial=p)

            cached = compute_series(run_obj, run, inputs, progress, on_partial=partial, focus=focus)
            self._store_series(store, cached, inputs, demo_id, revision, weights)
        with self._lock, contextlib.suppress(ValueError):  # larger than the whole cache
            self.series_cache[key] = cached
        return cached

    def _series_inputs(self, cfg: Any, demo_id: str, revision: int | None, progress) -> Any:
        """What the run reads of the demo: for a particle policy, the revision's playback
        (waiting for its rebuild when one is under way); for a vision one, the wrist videos."""
        from core.policy.series import inputs_from_demo

        demo = self.demo(demo_id)
        if cfg.variant != "particles":
            return inputs_from_demo(cfg, demo)
        pb = self.playback(demo_id, revision)
        if pb is None:
            progress(0.0, "waiting for the revision's playback")
            rev = self.latest_revision_number(demo_id) if revision is None else revision
            job = self.jobs.active(f"playback:{demo_id}:latest") or self.rebuild_playback(
                demo_id, None if rev == self.latest_revision_number(demo_id) else rev
            )
            job.wait()
            pb = self.playback(demo_id, revision)
            if pb is None:
                raise ValueError(f"demo {demo_id!r}: no playback of revision {rev} ({job.error})")
        inputs = inputs_from_demo(cfg, demo, particles=pb.particles)
        inputs.revision = self.latest_revision_number(demo_id) if revision is None else revision
        return inputs

    def _store_series(
        self, store: Any, series: Any, inputs: Any, demo_id: str, revision: Any, weights: str
    ) -> None:
        """Keep a series computed here with the run when it is the demo's current state (an
        older revision's stays in memory only); a read-only run folder is not an error."""
        if revision is not None and revision != self.latest_revision_number(demo_id):
            return
        try:
            store.save(series, inputs, device="cpu", weights=weights)
        except OSError as exc:
            import warnings

            warnings.warn(f"{store.dir}: chunk series not stored ({exc})", stacklevel=2)

    def rollout(
        self, demo_id: str, particles: np.ndarray, pose_now: np.ndarray, chunk: np.ndarray, tag: str
    ) -> Job:
        """Execute a chunk open-loop in the sim from `particles`; the job's result is the rope
        after the last action. One rollout at a time per `tag` (a tab)."""
        from app.server.compare import rollout

        params = self.demo(demo_id).rope_params()

        def work(progress: ProgressFn) -> np.ndarray:
            return rollout(particles, pose_now, chunk, params, progress)

        return self.start_job("rollout", f"rollout:{tag}", work)

    def train_sample_policies(self) -> Job:
        """Train the small sample policies (both variants) into <dataset>/runs/sample-*."""
        from app.server import compare

        def work(progress: ProgressFn) -> list[str]:
            return compare.train_sample_policies(self.path, progress=progress)

        return self.start_job("train", "train-sample", work)

    def live_sim(self, demo_id: str, revision: int | None) -> LiveSim:
        """A twin to step frame by frame from a revision's particles (RAW: perception's)."""
        demo = self.demo(demo_id)
        particles = self.skeleton(demo_id, revision).particles
        return LiveSim(particles, demo.poses(), demo.rope_params())

    # ------------------------------------------------------------------ export
    def export_target(self, out: str | Path) -> Path:
        """Where an export named `out` goes: inside `export_root` (taken relative to it; `..`,
        absolute paths and symlinks that lead out of it are refused), anywhere without one."""
        text = str(out)
        if not text.strip() or "\x00" in text:
            raise BadExportPathError("name the folder to export into")
        if self.export_root is None:
            target = Path(text).expanduser()
            return target if target.is_absolute() else (Path.cwd() / target).resolve()
        base = self.export_root.expanduser().resolve()
        if any(len(part.encode()) > 200 for part in Path(text).parts):  # + a temp suffix
            raise BadExportPathError(f"{text!r}: a folder name is longer than 200 bytes")
        try:
            target = (base / text).resolve()  # an absolute `out` replaces base; links followed
        except (OSError, RuntimeError) as exc:  # a symlink loop, a name too long
            raise BadExportPathError(f"{text!r} cannot be resolved: {exc}") from None
        if target == base or not target.is_relative_to(base):
            raise BadExportPathError(
                f"exports go into a folder inside the export root {base}; {text!r} is outside "
                f"it (give a folder name such as {self.path.name}-npz)"
            )
        return target

    def _export_checked(
        self, fmt: str, out: str | Path, splits: list[str] | None, overwrite: bool
    ) -> Path:
        """The export's folder once the request is known to be good (else why not)."""
        if fmt not in ("lerobot", "act-hdf5", "npz"):
            raise BadRequestError(f"format must be lerobot, act-hdf5 or npz, got {fmt!r}")
        target = self.export_target(out)
        known = set(self.dataset.splits)
        bad = [sp for sp in (splits or []) if sp not in known]
        if bad:
            raise BadRequestError(f"unknown split(s) {bad}; the dataset has {sorted(known)}")
        if target.exists() and not overwrite:
            raise ExportExistsError(
                f"{target} already exists: choose another folder, or overwrite it (the Export "
                'panel\'s "Overwrite" box; REST: "overwrite": true)'
            )
        return target

    def export(
        self,
        fmt: str,
        out: str | Path,
        splits: list[str] | None = None,
        reviewed_only: bool = False,
        progress: ProgressFn | None = None,
        overwrite: bool = False,
    ) -> dict[str, Any]:
        """core.export's export of the latest revision of each selected demo into
        `export_target(out)`; an existing folder only with `overwrite`."""
        from core.export.exporter import export_dataset

        target = self._export_checked(fmt, out, splits, overwrite)

        def cb(done: int, total: int) -> None:
            if progress is not None:
                progress(done / total if total else 1.0, f"demo {done}/{total}")

        try:
            result = export_dataset(
                self.dataset,
                target,
                fmt,
                splits=splits or None,
                reviewed_only=reviewed_only,
                progress=cb,
                overwrite=overwrite,
            )
        except OSError as exc:  # name the export, not the temp folder it was built in
            raise OSError(
                exc.errno, f"{exc.strerror or exc} while writing the export", str(target)
            ) from exc
        return {
            "format": fmt,
            "out": str(result.path),
            "n_episodes": result.n_episodes,
            "episodes": [e.get("id", e) if isinstance(e, dict) else e for e in result.episodes],
            "skipped": to_jsonable(result.skipped),
            "seconds": round(float(result.seconds), 3),
        }

    def export_job(
        self,
        fmt: str,
        out: str | Path,
        splits: list[str] | None = None,
        reviewed_only: bool = False,
        overwrite: bool = False,
    ) -> Job:
        """`export` in the background (progress per demo on the job); a bad path or an
        existing folder is refused before the job starts."""
        target = self._export_checked(fmt, out, splits, overwrite)

        def work(progress: ProgressFn) -> dict[str, Any]:
            return self.export(fmt, out, splits, reviewed_only, progress, overwrite)

        return self.start_job("export", f"export:{target}", work)


__all__ = [
    "BadExportPathError",
    "BadRequestError",
    "ExportExistsError",
    "EditError",
    "Event",
    "InspectorService",
    "NotFoundError",
    "SkeletonView",
    "validate_demo_id",
]
