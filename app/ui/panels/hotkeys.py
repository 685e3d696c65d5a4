"""Keyboard shortcuts of a tab (viser commands; Ctrl/Cmd+K lists them)."""

from __future__ import annotations

from typing import Any

from app.ui.actions import TabActions, TabView


def add_hotkeys(gui: Any, act: TabActions, view: TabView) -> None:
    if not hasattr(gui, "add_command"):
        return
    bindings = [
        ("Play / pause", "space", lambda: act.set_playing(not view.playing)),
        ("Step back", "arrowleft", lambda: act.step(-1)),
        ("Step forward", "arrowright", lambda: act.step(1)),
        ("First frame", "home", lambda: act.show_frame(0)),
        ("Last frame", "end", lambda: act.show_frame(view.n_frames - 1)),
        ("Undo", "U", act.undo),
        ("Redo", "R", act.redo),
        ("Apply edits", "A", act.apply),
    ]
    for label, key, fn in bindings:
        try:
            cmd = gui.add_command(label, hotkey=key)
        except Exception:
            continue
        cmd.on_trigger(lambda _, fn=fn: act.guarded(fn))
