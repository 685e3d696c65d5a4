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
        self.problem = gui.add_markdown("", visible=False)
        self.process_btn = gui.add_button("Process again", color="red", visible=False)
        self.process_btn.on_click(lambda _: act.guarded(act.process_demo))

        def open_choice(label: str) -> None:
            demo_id = self._demo_ids.get(label)
            if demo_id and demo_id != view.demo_id:
                act.guarded(act.open_demo, demo_id)

        on_choice(self.demo_dd, open_choice)
        view.watch("demos", self.refresh_list)
        view.watch("demo", self.refresh_list)
        view.watch("demo", self.refresh_info)
        view.watch("fix", self.refresh_info)
        view.watch("problem", self.refresh_problem)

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
        warn = "none" if not w else f"{len(w)}" + "".join(f"\n- {x}" for x in w)  # whole
        self.demo_info.content = (
            f"`{d['id']}` rope **{d['rope']}** · split {d['split']} · {d['n_frames']} frames  \n"
            f"review: **{d['review']['state']}** · latest revision: {d['revision']}  \n"
            f"perception warnings: {warn}"
        )

    def refresh_problem(self) -> None:
        """Why the open demo shows nothing, and the step that fixes it (kept until it shows)."""
        p, v = self.view.problem, self.view
        self.problem.visible = p is not None
        self.process_btn.visible = p is not None and p["state"] == "failed" and not p.get("force")
        if p is None:
            return
        if p["state"] == "processing":
            self.problem.content = (
                f"**`{v.demo_id}` has no perception result yet**: perceiving its snapshot and "
                "playing it back (the bar above shows how far) ..."
            )
            return
        cmd = f"ropetwin process {v.dataset_path} --demo {v.demo_id}"
        if p.get("force"):  # a broken derived file: perceive again from the snapshot
            step = f"run `{cmd} --force` (perceives again from the snapshot), then reopen it."
        else:
            step = (
                "repair or replace the file named above (from the capture), then press "
                f"**Process again**, or run `{cmd}`."
            )
        error = str(p["error"]).replace("/", "/\u200b")  # long paths wrap in the panel
        self.problem.content = f"**`{v.demo_id}` cannot be shown.** {error}  \nTo fix it: {step}"
