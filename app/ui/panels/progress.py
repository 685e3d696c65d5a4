"""One progress bar per tab for the background jobs it waits for (playback, chunks, ...)."""

from __future__ import annotations

from typing import Any

from app.ui.actions import TabView


class ProgressPanel:
    def __init__(self, gui: Any, view: TabView) -> None:
        self.bar = gui.add_progress_bar(0.0, visible=False)
        self.text = gui.add_markdown("", visible=False)
        view.watch("progress", self.show)

    def show(self, job: Any, label: str, left: int) -> None:
        """A watched job moved (bar + message) or ended (hidden once none is left)."""
        if job.state not in ("done", "failed"):
            self.bar.visible = True
            self.text.visible = True
            self.bar.animated = job.progress <= 0.1
            self.bar.value = 100.0 * job.progress
            self.text.content = f"{label}: {job.message or job.state}"
        elif left == 0:
            self.bar.visible = False
            self.text.visible = False
        else:
            self.text.content = f"{label}: {job.state}"
