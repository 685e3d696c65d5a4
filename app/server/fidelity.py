"""The service's rope-parameter and drift side (a part of InspectorService, as a mixin): each
rope's parameter versions, switching them, the "Fit rope parameters" job, a demo's drift and
the Drift view's wrist-camera images, and nominal vs fitted vs re-grounded drift of a demo.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from app.server.events import BadRequestError, Event, NotFoundError
from app.server.jobs import Job, ProgressFn

PARAM_KEYS = ("bend_stiffness", "twist_stiffness", "damping", "friction", "mass_per_m")


class FidelityService:
    """Mixed into InspectorService (uses its dataset, lock, jobs, events and playback cache)."""

    _projectors: dict[tuple[str, Any], Any]
    _variants: dict[tuple[str, int], dict[str, Any]]

    def _fidelity_caches(self) -> None:
        if not hasattr(self, "_projectors"):
            self._projectors, self._variants = {}, {}
            self._fid_lock = threading.Lock()

    # ------------------------------------------------------------------ rope parameters
    def ropes(self) -> list[str]:
        """The dataset's rope ids, sorted."""
        return sorted(self.dataset.ropes)

    def rope_info(self, rope_id: str) -> dict[str, Any]:
        """The rope's current version and every version (params, source, time, fit summary)."""
        try:
            current = self.dataset.rope_version(rope_id)
            versions = self.dataset.rope_versions(rope_id)
        except KeyError as exc:
            raise NotFoundError(str(exc.args[0])) from None
        return {
            "rope_id": rope_id,
            "current": current,
            "versions": [
                {
                    "number": v.number,
                    "source": v.source,
                    "time": v.time,
                    "params": {k: float(getattr(v.params, k)) for k in PARAM_KEYS},
                    "info": v.info or {},
                }
                for v in versions
            ],
        }

    def set_rope_version(self, rope_id: str, number: int) -> dict[str, Any]:
        """Make a stored version current; the rope's demos' playbacks are rebuilt with it."""
        try:
            self.dataset.set_rope_version(rope_id, int(number))
        except (KeyError, ValueError) as exc:
            raise BadRequestError(str(exc)) from None
        self._rope_changed(rope_id)
        self.publish(Event("rope", None, {"rope_id": rope_id, "version": int(number)}))
        return self.rope_info(rope_id)

    def _rope_changed(self, rope_id: str) -> None:
        ids = [i.id for i in self.dataset.list_demos() if i.rope_id == rope_id]
        with self._lock:
            for key in [k for k in self._playbacks if k[0] in ids]:
                del self._playbacks[key]
            for d in ids:
                self._summaries.pop(d, None)
        self._fidelity_caches()
        with self._fid_lock:
            for key in [k for k in self._projectors if k[0] in ids]:
                del self._projectors[key]
        for d in ids:  # tabs showing one reload it (and start its rebuild)
            self.publish(Event("playback", d, {"revision": self.latest_revision_number(d)}))

    def fit_rope_job(self, rope_id: str, budget: int = 37, popsize: int = 6) -> Job:
        """Fit the rope's parameters in the background (progress: candidates; partial: the
        objective of every candidate so far); the result becomes the current version."""
        from core.fidelity.rope_fit import fit_rope
        from core.fidelity.sysid import FitConfig

        self.dataset.rope_params(rope_id)  # KeyError now, not in the job
        cfg = FitConfig(budget=int(budget), popsize=int(popsize))

        def work(progress: ProgressFn) -> dict[str, Any]:
            progress(0.02, "loading observations")

            def cb(done: int, total: int, trace: Any) -> None:
                curve = [min(g["f"]) for g in trace.generations]
                progress(
                    0.05 + 0.85 * done / max(total, 1),
                    f"{done}/{total} candidates, best {trace.best_f:.3f}",
                    partial={"best_per_generation": curve},
                )

            out = fit_rope(self.dataset, rope_id, cfg=cfg, progress=cb)
            self._rope_changed(rope_id)
            self.publish(Event("rope", None, {"rope_id": rope_id, "version": out.version}))
            progress(1.0, f"version {out.version} current")
            return {
                "rope_id": rope_id,
                "version": out.version,
                "report": str(out.report_path),
                "objective_before": out.report["objective_before"],
                "objective_after": out.report["objective_after"],
                "skipped_demos": out.report["skipped_demos"],
                "best_per_generation": [min(g["f"]) for g in out.report["trace"]["generations"]],
            }

        return self.start_job("fit-rope", f"fit-rope:{rope_id}", work)

    # ------------------------------------------------------------------ drift
    def drift(self, demo_id: str) -> dict[str, Any] | None:
        """The demo's derived/drift.json (None before `process` measured it)."""
        from core.fidelity.drift import read_drift

        return read_drift(self.demo(demo_id))

    def drift_rows(self) -> list[dict[str, Any]]:
        """One drift summary row per demo that has one (the Drift view's sortable list)."""
        from core.data.errors import DemoFormatError
        from core.fidelity.drift import read_drift

        rows = []
        for info in self.dataset.list_demos():
            try:
                doc = read_drift(self.dataset.demo(info.id))
            except DemoFormatError:
                doc = None
            if doc is not None:
                rows.append({"id": info.id, "rope": info.rope_id, **doc["summary"]})
        return rows

    def wrist_view(self, demo_id: str, camera: str, frame: int) -> dict[str, np.ndarray]:
        """The Drift view's images of a wrist camera at a frame (core.fidelity WristProjector
        over the playback the tabs show)."""
        from core.fidelity.drift import WristProjector

        self._fidelity_caches()
        pb = self.playback(demo_id)
        key = (demo_id, id(pb))
        with self._fid_lock:
            proj = self._projectors.get(key)
        if proj is None:
            proj = WristProjector(self.demo(demo_id), pb)
            with self._fid_lock:
                self._projectors[key] = proj
        if not proj.cameras:
            raise ValueError(f"demo {demo_id} has no calibrated wrist camera")
        cam = camera if camera in proj.cameras else proj.cameras[0]
        frame = int(min(max(frame, 0), len(proj.playback.particles) - 1))
        return {"camera": cam, "cameras": proj.cameras, **proj.frame(cam, frame)}

    def wrist_cameras(self, demo_id: str) -> list[str]:
        from core.data.wrist_cameras import demo_wrist_cameras

        return [c.name for c in demo_wrist_cameras(self.demo(demo_id).path) or []]

    def later_snapshot_ropes(self, demo_id: str) -> dict[int, np.ndarray]:
        """{frame: rope perceived in each later snapshot} (from the perception cache)."""
        from core.fidelity.observations import load_snapshots

        snaps, _ = load_snapshots(self.demo(demo_id))
        return {s.frame: s.particles for s in snaps}

    def drift_variants_job(self, demo_id: str) -> Job:
        """Nominal vs current (fitted) vs current re-grounded twin of a demo: truth and
        later-snapshot distance per frame, wrist IoU, each measured like drift.json."""
        from core.fidelity.rope_fit import demo_scores, reground_seeds
        from core.fidelity.sysid import FitDemo, play

        demo = self.demo(demo_id)
        version = self.dataset.rope_version(demo.meta.rope_id)

        def work(progress: ProgressFn) -> dict[str, Any]:
            self._fidelity_caches()
            with self._fid_lock:
                if (demo_id, version) in self._variants:
                    return self._variants[(demo_id, version)]
            progress(0.05, "loading observations")
            fd = FitDemo.of(demo)
            nominal = self.dataset.rope_params(demo.meta.rope_id, 0)
            current = self.dataset.rope_params(demo.meta.rope_id, version)
            progress(0.2, "nominal and current parameters")
            rows = play([fd], [nominal, current])
            out = {
                "version": version,
                "nominal": demo_scores(fd, rows[0][0], 3),
                "fitted": demo_scores(fd, rows[1][0], 3),
            }
            seeds = reground_seeds(fd, current.length)
            if seeds:
                progress(0.7, "re-grounded")
                out["reground"] = demo_scores(fd, play([fd], [current], reground=[seeds])[0][0], 3)
            with self._fid_lock:
                self._variants[(demo_id, version)] = out
            return out

        return self.start_job("drift-variants", f"drift-variants:{demo_id}:{version}", work)
