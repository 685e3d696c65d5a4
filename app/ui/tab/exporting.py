"""A tab's output actions: export the dataset, write and download the demo's Rerun
recording. Mixed into `Tab`."""

from __future__ import annotations

from typing import Any

from app.ui.recording import record_demo


class ExportActions:
    """Both run as service jobs; the Export panel and the download follow them."""

    def export(
        self, fmt: str, out: str, splits: list[str], reviewed_only: bool, overwrite: bool = False
    ) -> None:
        """Export the dataset in the background into the export root (the Export panel
        follows the job); a bad folder or an existing one (without `overwrite`) raises why."""
        self.require_write()
        job = self.service.export_job(fmt, out, splits, reviewed_only, overwrite)
        self._emit("export", str(self.service.export_target(out)))
        self.jobs.watch(job, "export")

    def record(self) -> None:
        """Write the demo's Rerun recording in the background and download it in this tab."""
        self.require_write()
        demo_id = self.demo_id
        if demo_id is None:
            raise ValueError("no demo is open yet: pick one under 'Demo' first")
        out = self.service.path / "recordings" / f"{demo_id}.rrd"
        series = {k: v for k, v in self.series.items() if v is not None}

        def work(progress: Any) -> Any:
            return record_demo(self.service.demo(demo_id), out, series=series, progress=progress)

        job = self.service.start_job("record", f"record:{demo_id}", work)

        def done(j: Any) -> None:
            if j.state == "done":
                self.notify("Recording written", str(out))
                try:
                    self.client.send_file_download(
                        out.name, out.read_bytes(), save_immediately=True
                    )
                except Exception:
                    pass

        self.jobs.watch(job, "rerun recording", on_done=done)
