"""The Fix tab: author, revision history, crossing and node edits, undo/redo/apply, review,
and the Rerun recording of the demo."""

from __future__ import annotations

from typing import Any

from app.server.service import RAW
from app.ui.actions import TabActions, TabView
from app.ui.widgets import on_choice, set_dropdown

CROSSING_ACTIONS = {"flip over/under": "flip", "re-pair branches": "repair"}
RAW_LABEL = "perception (raw)"
LATEST = "latest"


class FixPanel:
    def __init__(self, gui: Any, act: TabActions, view: TabView) -> None:
        self.gui, self.view = gui, view
        self.revision_ids: dict[str, int | None] = {}
        self.author_text = gui.add_text("Author", initial_value="anonymous")
        self.rev_dd = gui.add_dropdown("Revision", [LATEST], hint="view any saved revision")
        self.status = gui.add_markdown("")
        self.cross_action = gui.add_dropdown(
            "Click on crossing", list(CROSSING_ACTIONS), initial_value="flip over/under"
        )
        self.crossing_dd = gui.add_dropdown("Crossing", ["(none)"])
        with gui.add_folder("Crossing / node edits"):
            flip_btn = gui.add_button("Flip over/under", icon=None)
            repair_btn = gui.add_button("Re-pair branches")
            self.node_num = gui.add_number("Node", initial_value=0, min=0, step=1)
            select_btn = gui.add_button("Select node (gizmo)")
            insert_btn = gui.add_button("Insert node after selected")
            delete_btn = gui.add_button("Delete selected node")
        with gui.add_folder("Edits"):
            undo_redo = gui.add_button_group("History", ["Undo", "Redo"])
            apply_btn = gui.add_button("Apply", color="green")
            restore_btn = gui.add_button("Restore viewed revision")
        review = gui.add_button_group("Review", ["Reviewed", "Rejected", "Unreviewed"])
        record_btn = gui.add_button("Record to Rerun (.rrd)")

        # On viser's event loop (async), so the tab has the new value before any later
        # message from this tab (an Apply click, a click on a crossing) is handled.
        @self.author_text.on_update
        async def _(_: Any) -> None:
            act.set_author(self.author_text.value)

        @self.cross_action.on_update
        async def _(_: Any) -> None:
            act.set_crossing_click(CROSSING_ACTIONS.get(self.cross_action.value, "flip"))

        on_choice(
            self.rev_dd,
            lambda label: act.guarded(act.view_revision_choice, self.revision_ids.get(label)),
        )

        def edit_crossing(op: str) -> None:
            act.add_edit({"op": op, "crossing": self._crossing_index()})

        flip_btn.on_click(lambda _: act.guarded(edit_crossing, "flip"))
        repair_btn.on_click(lambda _: act.guarded(edit_crossing, "repair"))
        select_btn.on_click(lambda _: act.guarded(act.select_node, int(self.node_num.value)))
        insert_btn.on_click(lambda _: act.guarded(act.insert_after_selected))
        delete_btn.on_click(lambda _: act.guarded(act.delete_selected))

        @undo_redo.on_click
        def _(event: Any) -> None:
            act.guarded(act.undo if event.target.value == "Undo" else act.redo)

        apply_btn.on_click(lambda _: act.guarded(act.apply))
        restore_btn.on_click(lambda _: act.guarded(act.restore_viewed))

        @review.on_click
        def _(event: Any) -> None:
            act.guarded(act.set_review, event.target.value.lower())

        record_btn.on_click(lambda _: act.guarded(act.record))
        view.watch("demo", self.refresh)
        view.watch("fix", self.refresh)

    def _crossing_index(self) -> int:
        v = self.crossing_dd.value
        if not v.startswith("C"):
            raise ValueError("this skeleton has no crossing")
        return int(v[1:].split(" ")[0])

    def refresh(self) -> None:
        """Revision picker, crossing list and the editing status of the open demo."""
        v = self.view
        if v.demo_id is None:
            return
        ids: dict[str, int | None] = {LATEST: None}
        for r in reversed(v.revision_rows()):
            what = ",".join(sorted({e.get("op", "?") for e in r["edits"]}))
            ids[f"r{r['number']} · {r['author']} · {what} · {r['time']}"] = r["number"]
        ids[RAW_LABEL] = RAW
        # Replaced whole: a pick handled meanwhile (another thread) reads the old or the new
        # labels, never a half-built map (a missing label would open the latest revision).
        self.revision_ids = ids
        current = LATEST
        if v.view_raw:
            current = RAW_LABEL
        elif not v.follow_latest:
            for k, n in ids.items():
                if n == v.view_revision and k != LATEST:
                    current = k
        set_dropdown(self.gui, self.rev_dd, list(ids), current)
        skel = v.preview
        crossings = skel.to_arclength() if skel is not None else []
        labels = [
            f"C{i} over@{c['s_over']:.2f} under@{c['s_under']:.2f} conf {c['confidence']:.2f}"
            for i, c in enumerate(crossings)
        ] or ["(none)"]
        set_dropdown(self.gui, self.crossing_dd, labels, self.crossing_dd.value)
        if self.crossing_dd.value not in labels:
            set_dropdown(self.gui, self.crossing_dd, labels, labels[0])
        base = (
            "raw perception"
            if v.view_revision is None
            else f"revision {v.view_revision}" + ("" if v.follow_latest else " (not latest)")
        )
        n_nodes = 0 if skel is None else len(skel.nodes)
        sel = "none" if v.selected_node is None else str(v.selected_node)
        pend = ", ".join(e["op"] for e in v.pending) or "none"
        self.status.content = (
            f"editing on **{base}** · {n_nodes} nodes · selected node {sel}  \n"
            f"pending edits ({len(v.pending)}): {pend}"
        )
        self.node_num.max = max(n_nodes - 1, 0)
