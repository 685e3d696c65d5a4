"""A tab's output actions: export the dataset, write and download the demo's Rerun
recording. Mixed into `Tab`."""

from __future__ import annotations

from typing import Any

from app.ui.recording import record_demo


class ExportActions:
    """Both run as service jobs; the Export panel and the download follow them."""

    def export(self, fmt: str, out: str, splits: list[str], reviewed_only: bool) -> None:
        """Export the dataset in the background (the Export panel follows the job)."""
        self.require_write()
        self._emit("export", out)
        self.jobs.watch(self.service.export_job(fmt, out, splits, reviewed_only), "export")

    def record(self) -> None:
        """Write the demo's Rerun recording in the background and download it in this tab."""
        self.require_write()
        demo_id = self.demo_id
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
