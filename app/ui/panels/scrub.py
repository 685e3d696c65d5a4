"""The Scrub tab: the frame slider (one path for a person's drag and the tab's own moves),
play / pause / step, speed, and Live (the twin stepped in the server while playing)."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from app.ui.actions import TabActions, TabView
from core.data.conventions import FPS


class ScrubPanel:
    def __init__(self, gui: Any, act: TabActions, view: TabView) -> None:
        self.view = view
        self._local = threading.local()  # holds `suppress`, per thread
        self.slider = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0)
        play_btns = gui.add_button_group("Play", ["◀", "Play", "Pause", "▶"])
        speed = gui.add_slider("Speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)
        live_cb = gui.add_checkbox(
            "Live sim", initial_value=False, hint="step the XPBD sim in the server while playing"
        )
        self.frame_text = gui.add_markdown("")

        @self.slider.on_update
        def _(_: Any) -> None:
            if not self._suppress:
                act.guarded(act.show_frame, int(self.slider.value))

        @play_btns.on_click
        def _(event: Any) -> None:
            v = event.target.value
            if v == "Play":
                act.set_playing(True)
            elif v == "Pause":
                act.set_playing(False)
            else:
                act.guarded(act.step, -1 if v == "◀" else 1)

        speed.on_update(lambda _: act.set_speed(float(speed.value)))
        live_cb.on_update(lambda _: act.set_live(bool(live_cb.value)))
        view.watch("demo", self._on_demo)
        view.watch("playback", self._on_playback)
        view.watch("building", self._on_playback)
        view.watch("frame", self._on_frame)

    @property
    def _suppress(self) -> bool:
        """True while this thread moves the slider to the shown frame (its callback must not
        render the frame again). Per thread: viser runs a server-side set's callbacks in the
        setting thread, while a person's drag arrives on another."""
        return getattr(self._local, "suppress", False)

    @_suppress.setter
    def _suppress(self, value: bool) -> None:
        self._local.suppress = value

    def set_frame(self, t: int) -> None:
        """Move the slider as a person would: its callback shows the frame."""
        self.slider.value = int(t)

    def _set_value(self, t: int) -> None:
        self._suppress = True
        try:
            self.slider.value = int(t)
        finally:
            self._suppress = False

    def _on_demo(self) -> None:
        self.slider.max = max(self.view.n_frames - 1, 1)
        self._set_value(0)

    def _on_playback(self) -> None:
        self.slider.max = max(self.view.n_frames - 1, 1)

    def _on_frame(self, t: int) -> None:
        v = self.view
        ms = f"{np.mean(v.frame_ms):.1f}" if v.frame_ms else "-"
        if v.live:
            src = "live sim"
        elif v.building is not None:
            src = f"new playback {v.building[0]}/{v.building[1]} frames"
        else:
            src = "cached playback" if v.playback is not None else "initial"
            if v.view_revision is not None and not v.view_raw:
                src += f" of revision {v.view_revision}"
        self.frame_text.content = (
            f"frame **{t}** / {v.n_frames - 1} · {t / FPS:.2f} s · {src} · server {ms} ms/frame"
        )
        if int(self.slider.value) != t:
            self._set_value(t)
