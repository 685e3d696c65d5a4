"""The Layers tab: one checkbox per scene layer, the colour legend, the keyboard help."""

from __future__ import annotations

from typing import Any

from app.ui import style
from app.ui.actions import TabActions, TabView
from app.ui.scene import DEFAULT_OFF, LAYERS


class LayersPanel:
    def __init__(self, gui: Any, act: TabActions, view: TabView) -> None:
        self.view = view
        self.checkboxes = {}
        for key, label in LAYERS.items():
            cb = gui.add_checkbox(label, initial_value=key not in DEFAULT_OFF)
            cb.on_update(lambda _, key=key, cb=cb: act.show_layer(key, cb.value))
            self.checkboxes[key] = cb
        gui.add_markdown("**Legend**")
        self.legend = gui.add_markdown(style.legend_markdown())
        gui.add_markdown(
            "Keys: Space play/pause, ←/→ step, Home/End first/last frame, "
            "U undo, R redo, A apply (Ctrl/Cmd+K lists commands)."
        )
        view.watch("demo", self._redraw_legend)
        view.watch("series", self._redraw_legend)

    def _redraw_legend(self) -> None:
        """The rope's own colour and the shown chunks' length."""
        self.legend.content = style.legend_markdown(self.view.rope_colour, self.view.chunk_size)
