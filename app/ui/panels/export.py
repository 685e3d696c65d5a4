"""The Export tab: format, splits, reviewed-only, the output folder (inside the export root,
the same rule as REST's), overwrite; progress and the result in words a user acts on."""

from __future__ import annotations

import re
from typing import Any

from app.ui.actions import TabActions, TabView

FORMATS = ["lerobot", "act-hdf5", "npz"]
_EXC_PREFIX = re.compile(r"^[A-Za-z_.]*(Error|Exception): ")


def user_message(error: str) -> str:
    """An export error as the panel shows it: what went wrong, without the exception class."""
    return _EXC_PREFIX.sub("", str(error).strip()) or "unknown error"


class ExportPanel:
    def __init__(self, gui: Any, act: TabActions, view: TabView) -> None:
        splits, default_out, root = view.export_defaults()
        self.format = gui.add_dropdown("Format", FORMATS, initial_value="npz")
        self.splits = {
            name: gui.add_checkbox(f"split: {name}", initial_value=True) for name in splits
        }
        self.reviewed = gui.add_checkbox("Reviewed only", initial_value=False)
        where = f"a folder in {root}" if root is not None else "a folder"
        self.out = gui.add_text("Output path", initial_value=default_out, hint=where)
        self.overwrite = gui.add_checkbox(
            "Overwrite", initial_value=False, hint="replace the folder if it exists"
        )
        gui.add_markdown(f"Exports go into `{root}`." if root is not None else "")
        button = gui.add_button("Export", color="blue")
        self.bar = gui.add_progress_bar(0.0)
        self.result = gui.add_markdown("")

        @self.format.on_update
        def _(_: Any) -> None:
            out = self.out.value.rstrip("/")
            head, _sep, name = out.rpartition("/")
            stem = name.rsplit("-", 1)[0] if "-" in name else name
            self.out.value = (
                f"{head}/{stem}-{self.format.value}" if head else f"{stem}-{self.format.value}"
            )

        def export() -> None:
            chosen = [name for name, cb in self.splits.items() if cb.value]
            try:
                act.export(
                    self.format.value,
                    self.out.value,
                    chosen,
                    bool(self.reviewed.value),
                    bool(self.overwrite.value),
                )
            except (ValueError, PermissionError, OSError) as exc:  # refused before it started
                self.bar.value = 0.0
                self.result.content = f"**Export not started:** {user_message(str(exc))}"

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
            r = job.result
            skipped = f" ({len(r['skipped'])} demo(s) skipped)" if r.get("skipped") else ""
            self.result.content = (
                f"wrote **{r['format']}** ({r['n_episodes']} episodes{skipped}) to `{r['out']}`"
            )
        else:
            self.bar.value = 0.0
            self.result.content = f"**Export failed:** {user_message(job.error or '')}"
