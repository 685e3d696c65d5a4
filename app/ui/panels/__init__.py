"""The inspector's panels (viser GUI) for one tab, one module per concern: the demo header,
the job progress bar, the Fix, Scrub, Compare, Export and Layers tabs, and the hotkeys.

Each panel gets the tab as `TabActions` (callbacks for its widgets) and `TabView` (what it
draws), and redraws on the topics it watches; the widgets are created in the order shown.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.ui.panels.compare import ComparePanel
from app.ui.panels.export import ExportPanel
from app.ui.panels.fix import FixPanel
from app.ui.panels.header import DemoHeader
from app.ui.panels.hotkeys import add_hotkeys
from app.ui.panels.layers import LayersPanel
from app.ui.panels.progress import ProgressPanel
from app.ui.panels.scrub import ScrubPanel


@dataclass
class Panels:
    """Every panel of one tab."""

    header: DemoHeader
    progress: ProgressPanel
    fix: FixPanel
    scrub: ScrubPanel
    compare: ComparePanel
    export: ExportPanel
    layers: LayersPanel


def build_panels(gui: Any, tab: Any) -> Panels:
    """Create one tab's GUI; `tab` is both its `TabActions` and its `TabView`."""
    gui.configure_theme(
        control_width="medium", dark_mode=False, show_logo=False, show_share_button=False
    )
    header = DemoHeader(gui, tab, tab)
    progress = ProgressPanel(gui, tab)
    tabs = gui.add_tab_group()
    with tabs.add_tab("Fix", icon=None):
        fix = FixPanel(gui, tab, tab)
    with tabs.add_tab("Scrub"):
        scrub = ScrubPanel(gui, tab, tab)
    with tabs.add_tab("Compare"):
        compare = ComparePanel(gui, tab, tab)
    with tabs.add_tab("Export"):
        export = ExportPanel(gui, tab, tab)
    with tabs.add_tab("Layers"):
        layers = LayersPanel(gui, tab, tab)
    add_hotkeys(gui, tab, tab)
    header.refresh_list()
    return Panels(header, progress, fix, scrub, compare, export, layers)
