"""The top of a tab: title, the write-token field (token-protected servers), the demo picker
(warnings first) and the open demo's summary."""

from __future__ import annotations

from typing import Any

from app.ui.actions import TabActions, TabView
from app.ui.widgets import on_choice, set_dropdown


class DemoHeader:
    def __init__(self, gui: Any, act: TabActions, view: TabView) -> None:
        self.gui, self.view = gui, view
        self._demo_ids: dict[str, str] = {}
        gui.add_markdown("**ropetwin inspector**")
        if view.needs_token:
            self.token_text = gui.add_text("Write token", initial_value="", hint="needed to save")

            @self.token_text.on_update
            def _(_: Any) -> None:
                ok = act.unlock(self.token_text.value)
                act.notify("Unlocked" if ok else "Wrong token", "" if ok else "saving stays off")

        self.demo_dd = gui.add_dropdown("Demo", ["(none)"], hint="warnings first, worst first")
        self.demo_info = gui.add_markdown("")

        def open_choice(label: str) -> None:
            demo_id = self._demo_ids.get(label)
            if demo_id and demo_id != view.demo_id:
                act.guarded(act.open_demo, demo_id)

        on_choice(self.demo_dd, open_choice)
        view.watch("demos", self.refresh_list)
        view.watch("demo", self.refresh_list)
        view.watch("demo", self.refresh_info)
        view.watch("fix", self.refresh_info)

    def refresh_list(self) -> None:
        ids: dict[str, str] = {}
        current = None
        for r in self.view.demo_rows():
            flag = "⚠ " if r["warnings"] else ""
            conf = f" conf {r['min_confidence']:.2f}" if r["n_crossings"] else ""
            rev = f" r{r['revision']}" if r["revision"] else ""
            label = f"{flag}{r['id']}{conf}{rev} · {r['review']}"
            ids[label] = r["id"]
            if r["id"] == self.view.demo_id:
                current = label
        self._demo_ids = ids  # whole (a pick on another thread never sees it half-built)
        options = list(ids) or ["(none)"]
        set_dropdown(self.gui, self.demo_dd, options, current or options[0])

    def refresh_info(self) -> None:
        d = self.view.demo_detail()
        if d is None:
            return
        w = d["warnings"]
        warn = "none" if not w else f"{len(w)}: " + "; ".join(x[:60] for x in w[:2])
        warn += " ..." if len(w) > 2 else ""
        self.demo_info.content = (
            f"`{d['id']}` rope **{d['rope']}** · split {d['split']} · {d['n_frames']} frames  \n"
            f"review: **{d['review']['state']}** · latest revision: {d['revision']}  \n"
            f"perception warnings: {warn}"
        )
