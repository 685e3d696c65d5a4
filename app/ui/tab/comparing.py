"""A tab's policy actions: pick a run per variant (its chunk series, shown as it is computed),
roll a chunk out open-loop (the ghost rope), train the sample policies. Mixed into `Tab`."""

from __future__ import annotations

from typing import Any

import numpy as np

from core.annotate.edit import EditError


class CompareActions:
    """The series and rollouts are service jobs; the tab shows their results when they come."""

    def select_run(self, variant: str, run: str | None) -> None:
        with self.lock:
            self.runs[variant] = run
            self.run_k[variant] = self._run_k(run) if run else None
            self.series[variant] = None
            self._emit("runs")
            if not run or self.demo_id is None:
                self._emit("series")
                self.show_frame(self.frame)
                return
            # computed (where not stored) from the frame on screen outwards, following it
            job = self.service.chunk_series(
                run, self.demo_id, self.view_revision, focus=lambda: self.frame
            )
            demo_id = self.demo_id

            def show(series: Any) -> None:
                with self.lock:
                    if self.demo_id != demo_id or self.runs[variant] != run:
                        return  # the person moved on
                    current = self.series.get(variant)
                    if current is not None and current.done >= series.done:
                        return
                    self.show_series(variant, series)

            def done(j: Any) -> None:
                if j.state == "done":
                    show(j.result)

            self.jobs.watch(
                job, f"{variant} chunks", on_done=done, on_partial=lambda j: show(j.partial)
            )

    def _run_k(self, run: str) -> int | None:
        """The run's chunk length, None when its config cannot be read (the series job says why)."""
        try:
            return self.service.run_chunk_size(run)
        except (OSError, ValueError):
            return None

    def show_series(self, variant: str, series: Any) -> None:
        """Show a chunk series (app.server.compare.ChunkSeries) for a variant."""
        with self.lock:
            self.series[variant] = series
            self._emit("series")
            self.show_frame(self.frame)

    def rollout(self, variant: str) -> None:
        """Run the chosen policy's chunk at the current frame open-loop; show the ghost rope."""
        with self.lock:
            s = self.series.get(variant)
            if s is None:
                raise EditError(f"pick a {variant} run first (its chunks are not computed)")
            t = self.frame
            particles, _, _ = self.frame_state(t)
            chunk = s.chunk_at(t)
            if chunk is None:
                raise EditError(f"the {variant} chunk at frame {t} is not computed yet")
            job = self.service.rollout(self.demo_id, particles, self.poses[t], chunk, str(id(self)))

        def done(j: Any) -> None:
            if j.state == "done":
                self.ghost = j.result
                with self.client.atomic():
                    self.layers.set_ghost(self.ghost)
                self._rollout_done(variant, t, len(chunk), j.result)

        self.jobs.watch(job, "rollout", on_done=done)

    def _rollout_done(self, variant: str, t: int, k: int, ghost: np.ndarray) -> None:
        msg = f"ghost rope: {variant} chunk from frame {t} executed open-loop"
        pb = self.playback
        if pb is not None:
            human = pb.particles[min(t + k, len(pb.particles) - 1)]
            d = float(np.mean(np.linalg.norm(np.asarray(human) - ghost, axis=1)))
            msg += f"; mean distance to the human's rope at frame {t + k}: {d * 1000:.1f} mm"
        self.notify("Rollout done", msg)
        self._emit("rollout", msg)

    def train_sample_policies(self) -> None:
        self.require_write()
        job = self.service.train_sample_policies()

        def done(j: Any) -> None:
            if j.state == "done":
                self._emit("runs")
                self.notify("Sample policies trained", ", ".join(j.result))

        self.jobs.watch(job, "training sample policies", on_done=done)
