"""The inspector's panels (viser GUI) for one tab: demo list, Fix, Scrub, Compare, Export,
Layers + legend. Widgets call the tab's `ClientSession`; the session calls back here to
refresh what is shown. Progress of background jobs is shown on one progress bar per tab.
"""

from __future__ import annotations

import asyncio
import threading
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from app.server.service import RAW
from app.ui import style
from app.ui.layers import DEFAULT_OFF, LAYERS

if TYPE_CHECKING:
    from app.server.client_session import ClientSession

CROSSING_ACTIONS = {"flip over/under": "flip", "re-pair branches": "repair"}
RAW_LABEL = "perception (raw)"
LATEST = "latest"


def build_panels(gui: Any, session: ClientSession) -> Panels:
    return Panels(gui, session)


def _print_error(fut: Any) -> None:
    exc = fut.exception()
    if exc is not None:
        traceback.print_exception(exc)


class Panels:
    """Handles of every widget of one tab and the refresh methods the session calls."""

    def __init__(self, gui: Any, s: ClientSession) -> None:
        self.gui = gui
        self.s = s
        self._demo_ids: dict[str, str] = {}
        self._rev_ids: dict[str, int | None] = {}
        self._jobs: dict[int, tuple] = {}  # id -> (label, on_done, on_partial, partial seen)
        self._local = threading.local()  # holds `_suppress`, per thread
        self._last_plot_t = -1
        gui.configure_theme(
            control_width="medium", dark_mode=False, show_logo=False, show_share_button=False
        )
        gui.add_markdown("**ropetwin inspector**")
        if s.inspector.token is not None:
            self.token_text = gui.add_text("Write token", initial_value="", hint="needed to save")

            @self.token_text.on_update
            def _(_: Any) -> None:
                ok = s.unlock(self.token_text.value)
                s.notify("Unlocked" if ok else "Wrong token", "" if ok else "saving stays off")

        self.demo_dd = gui.add_dropdown("Demo", ["(none)"], hint="warnings first, worst first")
        self.demo_info = gui.add_markdown("")
        self.progress = gui.add_progress_bar(0.0, visible=False)
        self.progress_text = gui.add_markdown("", visible=False)
        tabs = gui.add_tab_group()
        with tabs.add_tab("Fix", icon=None):
            self._build_fix(gui)
        with tabs.add_tab("Scrub"):
            self._build_scrub(gui)
        with tabs.add_tab("Compare"):
            self._build_compare(gui)
        with tabs.add_tab("Export"):
            self._build_export(gui)
        with tabs.add_tab("Layers"):
            self._build_layers(gui)
        self._build_hotkeys(gui)

        def open_choice(label: str) -> None:
            demo_id = self._demo_ids.get(label)
            if demo_id and demo_id != s.demo_id:
                s.guarded(s.open_demo, demo_id)

        self._on_choice(self.demo_dd, open_choice)

        s.service.jobs.add_listener(self._on_job)
        self.refresh_demo_list(s)

    # ------------------------------------------------------------------ building
    def _build_fix(self, gui: Any) -> None:
        s = self.s
        self.author_text = gui.add_text("Author", initial_value="anonymous")
        self.rev_dd = gui.add_dropdown("Revision", [LATEST], hint="view any saved revision")
        self.fix_status = gui.add_markdown("")
        self.cross_action = gui.add_dropdown(
            "Click on crossing", list(CROSSING_ACTIONS), initial_value="flip over/under"
        )
        self.crossing_dd = gui.add_dropdown("Crossing", ["(none)"])
        with gui.add_folder("Crossing / node edits"):
            self.flip_btn = gui.add_button("Flip over/under", icon=None)
            self.repair_btn = gui.add_button("Re-pair branches")
            self.node_num = gui.add_number("Node", initial_value=0, min=0, step=1)
            self.select_btn = gui.add_button("Select node (gizmo)")
            self.insert_btn = gui.add_button("Insert node after selected")
            self.delete_btn = gui.add_button("Delete selected node")
        with gui.add_folder("Edits"):
            undo_redo = gui.add_button_group("History", ["Undo", "Redo"])
            self.apply_btn = gui.add_button("Apply", color="green")
            self.restore_btn = gui.add_button("Restore viewed revision")
        review = gui.add_button_group("Review", ["Reviewed", "Rejected", "Unreviewed"])
        self.record_btn = gui.add_button("Record to Rerun (.rrd)")

        self._on_choice(
            self.rev_dd, lambda label: s.guarded(s.view_revision_choice, self._rev_ids.get(label))
        )

        def crossing_index() -> int:
            v = self.crossing_dd.value
            if not v.startswith("C"):
                raise ValueError("this skeleton has no crossing")
            return int(v[1:].split(" ")[0])

        self.flip_btn.on_click(
            lambda _: s.guarded(lambda: s.add_edit({"op": "flip", "crossing": crossing_index()}))
        )
        self.repair_btn.on_click(
            lambda _: s.guarded(lambda: s.add_edit({"op": "repair", "crossing": crossing_index()}))
        )
        self.select_btn.on_click(lambda _: s.guarded(s.select_node, int(self.node_num.value)))

        def insert() -> None:
            node = s.selected_node
            skel = s.preview
            if node is None or skel is None:
                raise ValueError("select a node first (click it or use 'Select node')")
            seg = min(node, len(skel.nodes) - 2)
            s.add_edit({"op": "insert", "segment": seg})

        def delete() -> None:
            if s.selected_node is None:
                raise ValueError("select a node first (click it or use 'Select node')")
            s.add_edit({"op": "delete", "node": int(s.selected_node)})

        self.insert_btn.on_click(lambda _: s.guarded(insert))
        self.delete_btn.on_click(lambda _: s.guarded(delete))

        @undo_redo.on_click
        def _(event: Any) -> None:
            s.guarded(s.undo if event.target.value == "Undo" else s.redo)

        self.apply_btn.on_click(lambda _: s.guarded(s.apply))
        self.restore_btn.on_click(lambda _: s.guarded(s.restore_viewed))

        @review.on_click
        def _(event: Any) -> None:
            s.guarded(s.set_review, event.target.value.lower())

        self.record_btn.on_click(lambda event: s.guarded(self._record, event.client))

    def _build_scrub(self, gui: Any) -> None:
        s = self.s
        self.frame_slider = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0)
        self.play_btns = gui.add_button_group("Play", ["◀", "Play", "Pause", "▶"])
        self.speed = gui.add_slider("Speed", min=0.1, max=4.0, step=0.1, initial_value=1.0)
        self.live_cb = gui.add_checkbox(
            "Live sim", initial_value=False, hint="step the XPBD sim in the server while playing"
        )
        self.frame_text = gui.add_markdown("")
        self.open_plot = None

        @self.frame_slider.on_update
        def _(_: Any) -> None:
            if not self._suppress:
                s.guarded(s.show_frame, int(self.frame_slider.value))

        @self.play_btns.on_click
        def _(event: Any) -> None:
            v = event.target.value
            if v == "Play":
                s.set_playing(True)
            elif v == "Pause":
                s.set_playing(False)
            else:
                s.guarded(s.step, -1 if v == "◀" else 1)

        @self.speed.on_update
        def _(_: Any) -> None:
            s.speed = float(self.speed.value)

        @self.live_cb.on_update
        def _(_: Any) -> None:
            with s.lock:
                s.live = bool(self.live_cb.value)
                s._live_sim = None
            s.guarded(s.show_frame, s.frame)

    def _build_compare(self, gui: Any) -> None:
        s = self.s
        self.run_dd = {
            "particles": gui.add_dropdown("Particle run", ["(none)"]),
            "vision": gui.add_dropdown("Vision run", ["(none)"]),
        }
        self.train_btn = gui.add_button("Train sample policies", visible=False)
        self.rollout_dd = gui.add_dropdown("Rollout policy", ["particles", "vision"])
        self.rollout_btn = gui.add_button("Rollout")
        self.numbers = gui.add_markdown("")
        self.l1_plot = None
        self._plot_container = gui.add_folder("L1 at end of chunk")

        for variant, dd in self.run_dd.items():

            def changed(value: str, variant: str = variant) -> None:
                s.guarded(s.select_run, variant, None if value == "(none)" else value)

            self._on_choice(dd, changed)

        self.train_btn.on_click(lambda _: s.guarded(self._train))
        self.rollout_btn.on_click(lambda _: s.guarded(s.rollout, self.rollout_dd.value))
        self.refresh_runs()

    def _build_export(self, gui: Any) -> None:
        s = self.s
        self.exp_format = gui.add_dropdown(
            "Format", ["lerobot", "act-hdf5", "npz"], initial_value="npz"
        )
        splits = sorted(s.service.dataset.splits) or ["train"]
        self.exp_splits = {
            name: gui.add_checkbox(f"split: {name}", initial_value=True) for name in splits
        }
        self.exp_reviewed = gui.add_checkbox("Reviewed only", initial_value=False)
        default_out = s.service.path.parent / "exports" / f"{s.service.path.name}-npz"
        self.exp_out = gui.add_text("Output path", initial_value=str(default_out))
        self.exp_btn = gui.add_button("Export", color="blue")
        self.exp_bar = gui.add_progress_bar(0.0)
        self.exp_result = gui.add_markdown("")

        @self.exp_format.on_update
        def _(_: Any) -> None:
            out = Path(self.exp_out.value)
            stem = out.name.rsplit("-", 1)[0] if "-" in out.name else out.name
            self.exp_out.value = str(out.parent / f"{stem}-{self.exp_format.value}")

        self.exp_btn.on_click(lambda _: s.guarded(self._export))

    def _build_layers(self, gui: Any) -> None:
        s = self.s
        self.layer_cbs = {}
        for key, label in LAYERS.items():
            cb = gui.add_checkbox(label, initial_value=key not in DEFAULT_OFF)

            def toggled(_: Any, key: str = key, cb: Any = cb) -> None:
                s.layers.set_visible(key, cb.value)
                if key == "particles" and cb.value:
                    s.guarded(s.show_frame, s.frame)

            cb.on_update(toggled)
            self.layer_cbs[key] = cb
        gui.add_markdown("**Legend**")
        self.legend = gui.add_markdown(style.legend_markdown())
        gui.add_markdown(
            "Keys: Space play/pause, ←/→ step, Home/End first/last frame, "
            "U undo, R redo, A apply (Ctrl/Cmd+K lists commands)."
        )

    def _build_hotkeys(self, gui: Any) -> None:
        s = self.s
        if not hasattr(gui, "add_command"):
            return
        bindings = [
            ("Play / pause", "space", lambda: s.set_playing(not s.playing)),
            ("Step back", "arrowleft", lambda: s.step(-1)),
            ("Step forward", "arrowright", lambda: s.step(1)),
            ("First frame", "home", lambda: self.set_frame_slider(0)),
            ("Last frame", "end", lambda: self.set_frame_slider(s.n_frames - 1)),
            ("Undo", "U", s.undo),
            ("Redo", "R", s.redo),
            ("Apply edits", "A", s.apply),
        ]
        for label, key, fn in bindings:
            try:
                cmd = gui.add_command(label, hotkey=key)
            except Exception:
                continue
            cmd.on_trigger(lambda _, fn=fn: s.guarded(fn))

    # ------------------------------------------------------------------ helpers
    @property
    def _suppress(self) -> bool:
        """True while this thread moves the frame slider itself (its callback must not render
        the frame again). Per thread: viser runs a server-side set's callbacks in the setting
        thread, while a person's drag arrives on another."""
        return getattr(self._local, "suppress", False)

    @_suppress.setter
    def _suppress(self, value: bool) -> None:
        self._local.suppress = value

    def author(self) -> str:
        return (self.author_text.value or "").strip() or "anonymous"

    def crossing_action(self) -> str:
        return CROSSING_ACTIONS.get(self.cross_action.value, "flip")

    def _on_choice(self, dd: Any, act: Callable[[str], None]) -> None:
        """Run `act(value)` in a worker thread when the person picks a value of `dd`.

        The value is read on viser's event loop the moment the tab's message has set it: read
        later in viser's thread pool, a refresh from another thread (another client saved)
        could already have put the old value back, and the person's choice was lost. Values
        the server sets itself (client_id None) are not choices and are ignored.
        """

        @dd.on_update
        async def _(event: Any) -> None:
            if event.client_id is None:
                return
            value = dd.value
            fut = asyncio.get_running_loop().run_in_executor(None, act, value)
            fut.add_done_callback(_print_error)

    def _set_dropdown(self, dd: Any, options: list[str], value: str) -> None:
        """Set a dropdown's options and value on viser's event loop, and wait for it.

        A person's choice is stored and read on that loop too (`_on_choice`), so no server
        refresh can land between the two: from another thread it could (the GIL switches
        threads at any bytecode), the callback then read the refresh's value and the choice
        was lost for good, since viser ignores a later pick of a value it already holds.
        """

        def put() -> None:
            dd.options = options
            if value in options:
                dd.value = value

        loop = getattr(self.gui, "_event_loop", None)
        try:
            on_loop = asyncio.get_running_loop() is loop
        except RuntimeError:
            on_loop = False
        if loop is None or on_loop or not loop.is_running():
            put()
            return

        async def put_async() -> None:
            put()

        try:
            asyncio.run_coroutine_threadsafe(put_async(), loop).result(timeout=30.0)
        except RuntimeError:  # the loop stopped (server shutting down)
            put()

    # ------------------------------------------------------------------ session callbacks
    def refresh_demo_list(self, s: ClientSession) -> None:
        rows = s.service.list_demos()
        self._demo_ids = {}
        current = None
        for r in rows:
            flag = "⚠ " if r["warnings"] else ""
            conf = f" conf {r['min_confidence']:.2f}" if r["n_crossings"] else ""
            rev = f" r{r['revision']}" if r["revision"] else ""
            label = f"{flag}{r['id']}{conf}{rev} · {r['review']}"
            self._demo_ids[label] = r["id"]
            if r["id"] == s.demo_id:
                current = label
        options = list(self._demo_ids) or ["(none)"]
        self._set_dropdown(self.demo_dd, options, current or options[0])

    def on_demo_opened(self, s: ClientSession) -> None:
        self.refresh_demo_list(s)
        self.frame_slider.max = max(s.n_frames - 1, 1)
        self._set_frame_value(0)
        self.refresh_fix(s)
        self.refresh_runs()
        self._make_l1_plot()
        self.numbers.content = ""
        self.legend.content = style.legend_markdown(getattr(s.layers, "rope_colour", (217, 51, 38)))

    def refresh_fix(self, s: ClientSession) -> None:
        if s.demo_id is None:
            return
        d = s.service.demo_detail(s.demo_id)
        w = d["warnings"]
        warn = "none" if not w else f"{len(w)}: " + "; ".join(x[:60] for x in w[:2])
        warn += " ..." if len(w) > 2 else ""
        self.demo_info.content = (
            f"`{d['id']}` rope **{d['rope']}** · split {d['split']} · {d['n_frames']} frames  \n"
            f"review: **{d['review']['state']}** · latest revision: {d['revision']}  \n"
            f"perception warnings: {warn}"
        )
        revs = s.service.revisions(s.demo_id)
        self._rev_ids = {LATEST: None}
        for r in reversed(revs):
            what = ",".join(sorted({e.get("op", "?") for e in r["edits"]}))
            self._rev_ids[f"r{r['number']} · {r['author']} · {what} · {r['time']}"] = r["number"]
        self._rev_ids[RAW_LABEL] = RAW
        current = LATEST
        if s.view_raw:
            current = RAW_LABEL
        elif not s.follow_latest:
            for k, v in self._rev_ids.items():
                if v == s.view_revision and k != LATEST:
                    current = k
        self._set_dropdown(self.rev_dd, list(self._rev_ids), current)
        skel = s.preview
        crossings = skel.to_arclength() if skel is not None else []
        labels = [
            f"C{i} over@{c['s_over']:.2f} under@{c['s_under']:.2f} conf {c['confidence']:.2f}"
            for i, c in enumerate(crossings)
        ] or ["(none)"]
        self._set_dropdown(self.crossing_dd, labels, self.crossing_dd.value)
        if self.crossing_dd.value not in labels:
            self._set_dropdown(self.crossing_dd, labels, labels[0])
        base = (
            "raw perception"
            if s.view_revision is None
            else f"revision {s.view_revision}" + ("" if s.follow_latest else " (not latest)")
        )
        n_nodes = 0 if skel is None else len(skel.nodes)
        sel = "none" if s.selected_node is None else str(s.selected_node)
        pend = ", ".join(e["op"] for e in s.pending) or "none"
        self.fix_status.content = (
            f"editing on **{base}** · {n_nodes} nodes · selected node {sel}  \n"
            f"pending edits ({len(s.pending)}): {pend}"
        )
        self.node_num.max = max(n_nodes - 1, 0)

    def watch_job(
        self,
        job: Any,
        label: str,
        on_done: Callable[[Any], None] | None = None,
        on_partial: Callable[[Any], None] | None = None,
    ) -> None:
        """Show the job's progress; `on_done(job)` when it ends, `on_partial(job)` whenever
        it has a newer `job.partial` (the result so far)."""
        self._jobs[job.id] = (label, on_done, on_partial, None)
        if job.done_event.is_set():
            self._on_job(job)
        else:
            self._show_progress(job, label)

    def _show_progress(self, job: Any, label: str) -> None:
        self.progress.visible = True
        self.progress_text.visible = True
        self.progress.animated = job.progress <= 0.1
        self.progress.value = 100.0 * job.progress
        self.progress_text.content = f"{label}: {job.message or job.state}"

    def _on_job(self, job: Any) -> None:
        entry = self._jobs.get(job.id)
        if entry is None or self.s.closed:
            return
        label, on_done, on_partial, seen = entry
        if job.state in ("done", "failed"):
            self._jobs.pop(job.id, None)
            if job.state == "failed":
                self.s.notify(f"{label} failed", job.error or "", error=True)
            if on_done is not None:
                try:
                    on_done(job)
                except Exception as exc:
                    self.s.notify(f"{label}", f"{type(exc).__name__}: {exc}", error=True)
            if not self._jobs:
                self.progress.visible = False
                self.progress_text.visible = False
            else:
                self.progress_text.content = f"{label}: {job.state}"
        else:
            self._show_progress(job, label)
            part = job.partial
            if on_partial is not None and part is not None and part is not seen:
                self._jobs[job.id] = (label, on_done, on_partial, part)
                try:
                    on_partial(job)
                except Exception as exc:
                    self.s.notify(f"{label}", f"{type(exc).__name__}: {exc}", error=True)

    def _set_frame_value(self, t: int) -> None:
        self._suppress = True
        try:
            self.frame_slider.value = int(t)
        finally:
            self._suppress = False

    def set_frame_slider(self, t: int) -> None:
        """Move the slider; its callback updates the scene (one path for scrub and play)."""
        self.frame_slider.value = int(t)

    def on_frame(self, s: ClientSession, t: int) -> None:
        ms = f"{np.mean(s.frame_ms):.1f}" if s.frame_ms else "-"
        src = "live sim" if s.live else ("cached playback" if s.playback is not None else "initial")
        self.frame_text.content = (
            f"frame **{t}** / {s.n_frames - 1} · {t / 30.0:.2f} s · {src} · server {ms} ms/frame"
        )
        if int(self.frame_slider.value) != t:
            self._set_frame_value(t)
        self._update_cursor(s, t)

    def on_play_state(self, s: ClientSession) -> None:
        pass

    def on_playback_ready(self, s: ClientSession) -> None:
        self.frame_slider.max = max(s.n_frames - 1, 1)

    # ------------------------------------------------------------------ compare panel
    def refresh_runs(self) -> None:
        runs = self.s.service.list_runs()
        for variant, dd in self.run_dd.items():
            names = ["(none)"] + [r["name"] for r in runs if r["variant"] == variant]
            cur = self.s.runs.get(variant) or "(none)"
            self._set_dropdown(dd, names, cur if cur in names else "(none)")
        self.train_btn.visible = not any(r["variant"] in ("particles", "vision") for r in runs)

    def _train(self) -> None:
        from app.server import compare

        s = self.s
        s.require_write()
        job = s.service.jobs.submit(
            "train",
            "train-sample",
            lambda progress: compare.train_sample_policies(s.service.path, progress=progress),
        )

        def done(j: Any) -> None:
            if j.state == "done":
                self.refresh_runs()
                s.notify("Sample policies trained", ", ".join(j.result))

        self.watch_job(job, "training sample policies", on_done=done)

    def _make_l1_plot(self) -> None:
        from viser import uplot

        if self.l1_plot is not None:
            self.l1_plot.remove()
        x, data = self._plot_data(self.s, self.s.frame)
        series = (
            uplot.Series(label="frame"),
            uplot.Series(
                label="particles L1", stroke=style.hex_colour(style.PARTICLE_POLICY), width=2
            ),
            uplot.Series(label="vision L1", stroke=style.hex_colour(style.VISION_POLICY), width=2),
            uplot.Series(label="cursor", stroke="#444444", width=1, fill="rgba(0,0,0,0.3)"),
        )
        with self._plot_container:
            self.l1_plot = self.gui.add_uplot(
                (x, *data),
                series,
                title="L1 at end of chunk (x1e-3) vs frame",
                aspect=1.6,
                scales={"x": {"time": False}},
            )

    def _plot_data(self, s: ClientSession, t: int) -> tuple[np.ndarray, list[np.ndarray]]:
        n = max(s.n_frames, 1)
        x = np.arange(n, dtype=np.float64)
        ys = []
        for variant in ("particles", "vision"):
            ser = s.series.get(variant)
            ys.append(
                np.zeros(n) if ser is None else np.resize(ser.l1_end * 1e3, n).astype(np.float64)
            )
        top = max(float(max(y.max() for y in ys)), 1e-3)
        cursor = np.where(np.abs(x - t) < 0.5, top, 0.0)
        return x, [*ys, cursor]

    def _update_cursor(self, s: ClientSession, t: int) -> None:
        if self.l1_plot is None or t == self._last_plot_t:
            return
        self._last_plot_t = t
        x, data = self._plot_data(s, t)
        self.l1_plot.data = (x, *data)

    def on_series(self, s: ClientSession) -> None:
        self._last_plot_t = -1
        self._update_cursor(s, s.frame)
        lines = [
            "| policy | run | L1 k=20 @ t=0 (1e-3) | mean L1 (1e-3) | infer ms |",
            "|---|---|---|---|---|",
        ]
        for variant in ("particles", "vision"):
            ser = s.series.get(variant)
            if ser is None:
                continue
            n = ser.numbers()
            run = ser.run
            if not ser.complete:
                run += f" (computing: {ser.done}/{len(ser.chunks)} frames)"
            lines.append(
                f"| {variant} | {run} | {n['l1_k_initial_e3']:.2f} | {n['l1_k_mean_e3']:.2f} "
                f"| {n['infer_ms_mean']:.1f} ± {n['infer_ms_std']:.1f} |"
            )
        self.numbers.content = "\n".join(lines) if len(lines) > 2 else ""

    def on_rollout(self, s: ClientSession, variant: str, t: int, ghost: np.ndarray) -> None:
        msg = f"ghost rope: {variant} chunk from frame {t} executed open-loop"
        pb = s.playback
        if pb is not None:
            human = pb.particles[min(t + 20, len(pb.particles) - 1)]
            d = float(np.mean(np.linalg.norm(np.asarray(human) - ghost, axis=1)))
            msg += f"; mean distance to the human's rope at frame {t + 20}: {d * 1000:.1f} mm"
        s.notify("Rollout done", msg)
        self.numbers.content = (self.numbers.content or "") + f"\n\n{msg}"

    # ------------------------------------------------------------------ export / record
    def _export(self) -> None:
        s = self.s
        s.require_write()
        splits = [name for name, cb in self.exp_splits.items() if cb.value]
        fmt = self.exp_format.value
        out = self.exp_out.value
        reviewed = bool(self.exp_reviewed.value)
        self.exp_bar.value = 0.0
        self.exp_bar.animated = True
        self.exp_result.content = f"exporting to `{out}` ..."

        def work(progress: Any) -> Any:
            def prog(frac: float, msg: str) -> None:
                progress(frac, msg)
                self.exp_bar.value = 100.0 * frac

            return s.service.export(fmt, out, splits, reviewed, progress=prog)

        job = s.service.jobs.submit("export", f"export:{out}", work)

        def done(j: Any) -> None:
            self.exp_bar.animated = False
            if j.state == "done":
                self.exp_bar.value = 100.0
                self.exp_result.content = f"wrote **{fmt}** to `{j.result['out']}`"
            else:
                self.exp_bar.value = 0.0
                self.exp_result.content = f"export failed: {j.error}"

        self.watch_job(job, "export", on_done=done)

    def _record(self, client: Any) -> None:
        from app.server.recording import record_demo

        s = self.s
        s.require_write()
        out = s.service.path / "recordings" / f"{s.demo_id}.rrd"
        demo_id = s.demo_id
        series = {k: v for k, v in s.series.items() if v is not None}

        def work(progress: Any) -> Any:
            return record_demo(s.service.demo(demo_id), out, series=series, progress=progress)

        job = s.service.jobs.submit("record", f"record:{demo_id}", work)

        def done(j: Any) -> None:
            if j.state == "done":
                s.notify("Recording written", str(out))
                try:
                    client.send_file_download(out.name, out.read_bytes(), save_immediately=True)
                except Exception:
                    pass

        self.watch_job(job, "rerun recording", on_done=done)

    def close(self) -> None:
        self.s.service.jobs.remove_listener(self._on_job)
