"""Keyboard shortcuts of a tab (viser commands; Ctrl/Cmd+K lists them).

viser's camera controls also turn the view while an arrow key is held (they listen on the
document and go by `event.code`), so the step keys would step the frame and turn the camera.
`KEEP_CAMERA_JS` runs in the tab once: on their way up through the page body, ArrowLeft /
ArrowRight keydowns lose their `code` before they reach the document, so the camera ignores
them while the hotkeys (Mantine's, matched by `event.key`) still step; ArrowUp/ArrowDown still
orbit. A focused slider steps by itself (its keydown goes no further). This relies on viser
1.1's RunJavascriptMessage and its camera keys going by `code` (viser is pinned).
"""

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
    keep_camera_on_step_keys(gui)


KEEP_CAMERA_JS = """
if (!window.__ropetwinStepKeys) {
  window.__ropetwinStepKeys = true;
  const codes = new Set(["ArrowLeft", "ArrowRight"]);
  document.body.addEventListener("keydown", (event) => {
    if (!codes.has(event.code)) return;
    const t = event.target;
    if (t && t.closest && t.closest('[role="slider"]')) {
      event.stopPropagation();  // the slider has stepped (its own handler ran first)
      return;
    }
    Object.defineProperty(event, "code", { value: "" });
  });
}
"""


def keep_camera_on_step_keys(gui: Any) -> None:
    """Send KEEP_CAMERA_JS to the tab (viser's RunJavascriptMessage, as its Plotly support
    does); a viser without it keeps its camera keys."""
    try:
        from viser._messages import RunJavascriptMessage

        gui._websock_interface.queue_message(RunJavascriptMessage(source=KEEP_CAMERA_JS))
    except (ImportError, AttributeError):
        pass
