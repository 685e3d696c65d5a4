"""The Export tab: format, splits, reviewed-only, output folder; progress and the result."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from app.ui.actions import TabActions, TabView

FORMATS = ["lerobot", "act-hdf5", "npz"]


class ExportPanel:
    def __init__(self, gui: Any, act: TabActions, view: TabView) -> None:
        splits, default_out = view.export_defaults()
        self.format = gui.add_dropdown("Format", FORMATS, initial_value="npz")
        self.splits = {
            name: gui.add_checkbox(f"split: {name}", initial_value=True) for name in splits
        }
        self.reviewed = gui.add_checkbox("Reviewed only", initial_value=False)
        self.out = gui.add_text("Output path", initial_value=str(default_out))
        button = gui.add_button("Export", color="blue")
        self.bar = gui.add_progress_bar(0.0)
        self.result = gui.add_markdown("")

        @self.format.on_update
        def _(_: Any) -> None:
            out = Path(self.out.value)
            stem = out.name.rsplit("-", 1)[0] if "-" in out.name else out.name
            self.out.value = str(out.parent / f"{stem}-{self.format.value}")

        def export() -> None:
            chosen = [name for name, cb in self.splits.items() if cb.value]
            act.export(self.format.value, self.out.value, chosen, bool(self.reviewed.value))

        button.on_click(lambda _: act.guarded(export))
        view.watch("export", self._started)
        view.watch("progress", self._progress)

    def _started(self, out: str) -> None:
        self.bar.value = 0.0
        self.bar.animated = True
        self.result.content = f"exporting to `{out}` ..."

    def _progress(self, job: Any, label: str, left: int) -> None:
        if job.kind != "export":
            return
        if job.state == "running":
            self.bar.value = 100.0 * job.progress
            return
        if job.state not in ("done", "failed"):
            return
        self.bar.animated = False
        if job.state == "done":
            self.bar.value = 100.0
            self.result.content = f"wrote **{job.result['format']}** to `{job.result['out']}`"
        else:
            self.bar.value = 0.0
            self.result.content = f"export failed: {job.error}"
