"""A tab's editing actions: select, flip/re-pair/move/insert/delete (pending, with undo/redo),
Apply (a new revision at once), restore an old revision, review. Mixed into `Tab`."""

from __future__ import annotations

from typing import Any

import numpy as np

from app.server.service import RAW
from core.annotate.edit import EditableSkeleton, EditError


class EditingActions:
    """Pending edits are checked against the preview as they are made; applied ones are undone
    by appending the revision before them (history is never rewritten)."""

    def redraw_skeleton(self) -> None:
        skel = self.preview
        if skel is None:
            return
        with self.client.atomic():
            self.layers.set_skeleton(
                skel.nodes,
                skel.segment_colours(),
                skel.to_arclength(),
                self.selected_node,
                bool(self.pending),
                self._on_node_click,
                self._on_crossing_click,
            )
            self._place_gizmo(skel)

    def _place_gizmo(self, skel: EditableSkeleton) -> None:
        node = self.selected_node
        if node is None or node >= len(skel.nodes):
            self.layers.set_gizmo(None, None)
            return

        def moved(position: np.ndarray) -> None:
            self.guarded(self.add_edit, {"op": "move", "node": node, "position": position.tolist()})

        self.layers.set_gizmo(skel.nodes[node], moved)

    def _on_node_click(self, event: Any) -> None:
        idx = event.instance_index
        if idx is None:
            return
        self.guarded(self.select_node, int(idx))

    def _on_crossing_click(self, event: Any) -> None:
        idx = event.instance_index
        if idx is None:
            return
        self.guarded(self.add_edit, {"op": self.crossing_op, "crossing": int(idx)})

    def select_node(self, idx: int | None) -> None:
        with self.lock:
            self.selected_node = idx
            self._emit("fix")
            self.redraw_skeleton()

    def add_edit(self, edit: dict[str, Any]) -> None:
        """Add one pending edit (validated against the preview right away)."""
        with self.lock:
            skel = self.preview
            if skel is None:
                raise EditError("no skeleton loaded")
            new = skel.apply(edit)  # raises EditError on a bad edit
            self.pending.append(edit)
            self.redo_stack.clear()
            if edit["op"] == "delete":
                self.selected_node = None
            elif edit["op"] == "insert":
                self.selected_node = int(edit["segment"]) + 1
            if self.selected_node is not None and self.selected_node >= len(new.nodes):
                self.selected_node = None
            self._emit("fix")
            self.redraw_skeleton()

    def insert_after_selected(self) -> None:
        """Insert a node on the segment after the selected node (the last segment at the end)."""
        with self.lock:
            node, skel = self.selected_node, self.preview
            if node is None or skel is None:
                raise ValueError("select a node first (click it or use 'Select node')")
            self.add_edit({"op": "insert", "segment": min(node, len(skel.nodes) - 2)})

    def delete_selected(self) -> None:
        with self.lock:
            if self.selected_node is None:
                raise ValueError("select a node first (click it or use 'Select node')")
            self.add_edit({"op": "delete", "node": int(self.selected_node)})

    def undo(self) -> None:
        with self.lock:
            if self.pending:
                self.redo_stack.append(self.pending.pop())
                self.selected_node = None
                self._emit("fix")
                self.redraw_skeleton()
            elif self.applied_undo:
                target = self.applied_undo.pop()
                current = self.view_revision
                if target is None:
                    self.notify("Nothing to undo", "the first revision stays (history is kept)")
                    self.applied_undo.append(target)
                    return
                self._restore(target)
                self.applied_redo.append(current)
            else:
                self.notify("Nothing to undo")

    def redo(self) -> None:
        with self.lock:
            if self.redo_stack:
                self.pending.append(self.redo_stack.pop())
                self._emit("fix")
                self.redraw_skeleton()
            elif self.applied_redo:
                target = self.applied_redo.pop()
                prev = self.view_revision
                self._restore(target)
                self.applied_undo.append(prev)
            else:
                self.notify("Nothing to redo")

    def _restore(self, number: int) -> None:
        self.require_write()
        latest = self.service.latest_revision_number(self.demo_id)
        self.service.restore_revision(self.demo_id, number, latest, self.author)
        self.follow_latest = True

    def restore_viewed(self) -> None:
        with self.lock:
            target = RAW if self.view_raw else self.view_revision
            if target is None:
                raise EditError("nothing to restore: this demo has no revision yet")
            prev = self.service.latest_revision_number(self.demo_id)
            self._restore(target)
            self.applied_undo.append(prev)

    def apply(self) -> None:
        """Save the pending edits as a new revision at once; the playback rebuilds behind."""
        from core.data.revisions import StaleRevisionError

        self.require_write()
        with self.lock:
            if not self.pending:
                self.notify("Nothing to apply", "make an edit first")
                return
            edits = list(self.pending)
            base = self.view_revision
            try:
                out = self.service.submit_corrections(self.demo_id, base, self.author, edits)
            except StaleRevisionError as exc:
                self.notify(
                    "Someone saved first",
                    f"{exc}. Your edits are kept; look at the latest revision and redo them.",
                    error=True,
                )
                return
            self.pending, self.redo_stack = [], []
            self.applied_undo.append(base)
            self.applied_redo.clear()
            self.follow_latest = True
            self._load_skeleton(out["revision"])
            if out.get("job"):  # its frames show as they are simulated (the rebuild joined)
                self._load_playback()
                self.show_frame(self.frame_wanted)
            self._emit("fix")
            self.notify("Saved", f"revision {out['revision']} of {self.demo_id}")

    def set_review(self, state: str) -> None:
        self.require_write()
        self.service.set_review(self.demo_id, state, self.author)
