"""One browser tab's state and actions: which demo/revision/frame it shows, its pending edits.

Every tab gets its own scene and panels (client.scene / client.gui), so two tabs can show two
demos or two policies independently. Edits are kept pending (undo/redo) until "Apply" saves
them as a new revision through the shared `InspectorService`; other tabs hear about it
through the service's events.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from app.server.service import RAW, Event, NotFoundError
from app.ui.layers import SceneLayers
from core.annotate.edit import EditableSkeleton, EditError
from core.perception.derived import initial_particles, read_perception

if TYPE_CHECKING:
    from app.server.inspector import Inspector

CHUNK = 20
FPS = 30


class ClientSession:
    """State machine behind one tab's panels; all public methods are safe from any thread."""

    def __init__(self, inspector: Inspector, client: Any) -> None:
        from app.ui import panels

        self.inspector = inspector
        self.service = inspector.service
        self.client = client
        self.lock = threading.RLock()
        self.layers = SceneLayers(client.scene)
        self.demo_id: str | None = None
        self.follow_latest = True
        self.view_revision: int | None = None  # revision the skeleton came from
        self.view_raw = False  # showing the raw perception although revisions exist
        self.base_skel: EditableSkeleton | None = None
        self.pending: list[dict[str, Any]] = []
        self.redo_stack: list[dict[str, Any]] = []
        self.applied_undo: list[int | None] = []  # revisions to go back to
        self.applied_redo: list[int] = []
        self.selected_node: int | None = None
        self.gizmo: Any = None
        self.poses: np.ndarray | None = None
        self.playback: Any = None
        self.playback_revision: int | None = None
        self.n_frames = 1
        self.frame = 0
        self.playing = False
        self.speed = 1.0
        self.live = False
        self._live_sim: Any = None
        self._live_frame = -1
        self._play_thread: threading.Thread | None = None
        self.frame_ms: deque[float] = deque(maxlen=120)
        self.runs: dict[str, str | None] = {"particles": None, "vision": None}
        self.series: dict[str, Any] = {"particles": None, "vision": None}
        self.ghost: np.ndarray | None = None
        self.closed = False
        self.write_ok = inspector.token is None  # a token-protected server: locked until given
        self.panels = panels.build_panels(client.gui, self)
        demos = self.service.list_demos()
        if demos:
            self.open_demo(demos[0]["id"])

    # ------------------------------------------------------------------ helpers
    def notify(self, title: str, body: str = "", error: bool = False) -> None:
        try:
            self.client.add_notification(
                title, body, auto_close_seconds=6.0, color="red" if error else None
            )
        except Exception:
            pass

    def guarded(self, fn, *args, **kwargs) -> Any:
        """Run a UI action; any error becomes a notification (the server keeps running)."""
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            traceback.print_exc()
            self.notify("Error", f"{type(exc).__name__}: {exc}", error=True)
            return None

    def unlock(self, token: str) -> bool:
        """Accept the server's write token for this tab (compared in constant time)."""
        import secrets

        expected = self.inspector.token
        self.write_ok = expected is None or secrets.compare_digest(str(token), expected)
        return self.write_ok

    def require_write(self) -> None:
        """Saving needs the token on a protected server, as REST writes do."""
        if not self.write_ok:
            raise PermissionError("this server needs its write token: enter it under 'Write token'")

    @property
    def preview(self) -> EditableSkeleton | None:
        """The skeleton as shown: the revision's plus the pending edits."""
        if self.base_skel is None:
            return None
        return self.base_skel.apply_all(self.pending)

    # ------------------------------------------------------------------ demo / revision
    def open_demo(self, demo_id: str, revision: int | None = None) -> None:
        """Show a demo: cloud and table once, skeleton, playback, chunks; frame 0."""
        with self.lock:
            self.stop_playing()
            demo = self.service.demo(demo_id)
            self.demo_id = demo_id
            self.follow_latest = revision is None
            self.pending, self.redo_stack = [], []
            self.applied_undo, self.applied_redo = [], []
            self.selected_node = None
            self.ghost = None
            self.series = {"particles": None, "vision": None}
            self._live_sim = None
            params = demo.rope_params()
            self.poses = demo.poses()
            self.n_frames = len(self.poses)
            res = read_perception(demo)
            with self.client.atomic():
                if res is not None and len(res.cloud.points):
                    self.layers.set_cloud(res.cloud.points, res.cloud.colours)
                    centre = np.median(res.cloud.points, axis=0)
                else:
                    self.layers.set_cloud(np.zeros((0, 3)), np.zeros((0, 3)))
                    centre = self.poses[0, :3]
                self.layers.set_table(centre, 1.2)
                self.layers.set_rope_geometry(params.n_particles, params.radius, params.colour)
                from core.sim.gripper import gripper_mesh

                self.layers.set_gripper_meshes(gripper_mesh)
                self.layers.set_ghost(None)
            self._load_skeleton(revision)
            self._load_playback()
            self.frame = 0
            self.panels.on_demo_opened(self)
            self._look_at(centre)
            self.show_frame(0)
            for variant, run in self.runs.items():
                if run:
                    self.select_run(variant, run)

    def _look_at(self, centre: np.ndarray) -> None:
        try:
            cam = self.client.camera
            # position first: setting it moves look_at along with it.
            cam.position = (float(centre[0]), float(centre[1]) - 0.3, 0.6)
            cam.look_at = tuple(float(v) for v in (centre[0], centre[1], 0.0))
            cam.up_direction = (0.0, 0.0, 1.0)
        except Exception:
            pass

    @property
    def playback_key(self) -> int | None:
        """Which playback the tab shows: RAW, a revision number, or None (no revision yet)."""
        return RAW if self.view_raw else self.view_revision

    def _load_skeleton(self, revision: int | None) -> None:
        self.view_raw = revision == RAW
        try:
            view = self.service.skeleton(self.demo_id, revision)
        except NotFoundError as exc:
            self.base_skel = None
            self.view_revision = None
            self.notify("No skeleton", str(exc), error=True)
            self.redraw_skeleton()
            return
        self.base_skel = view.skeleton
        self.view_revision = view.revision
        self.redraw_skeleton()

    def _load_playback(self) -> None:
        rev = self.playback_key
        pb = self.service.playback(self.demo_id, rev)
        self.playback = pb
        self.playback_revision = rev
        if pb is None:
            latest = self.service.latest_revision_number(self.demo_id)
            job = self.service.rebuild_playback(self.demo_id, None if rev == latest else rev)
            self.panels.watch_job(job, "playback")
        else:
            self.n_frames = min(len(pb.particles), len(self.poses))

    def view_revision_choice(self, choice: int | None) -> None:
        """Switch the viewed revision (None = follow the latest)."""
        with self.lock:
            if self.pending:
                self.notify("Pending edits dropped", f"{len(self.pending)} unapplied edits")
            self.pending, self.redo_stack = [], []
            self.follow_latest = choice is None
            self.selected_node = None
            self._load_skeleton(choice)
            self._load_playback()
            self.panels.refresh_fix(self)
            self.show_frame(self.frame)

    # ------------------------------------------------------------------ skeleton editing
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
        if self.gizmo is not None:
            self.gizmo.remove()
            self.gizmo = None
        if self.selected_node is None or self.selected_node >= len(skel.nodes):
            return
        p = skel.nodes[self.selected_node]
        self.gizmo = self.client.scene.add_transform_controls(
            "/skeleton_gizmo",
            scale=0.06,
            disable_rotations=True,
            depth_test=False,
            position=tuple(float(v) for v in p),
        )
        node = self.selected_node

        @self.gizmo.on_update
        def _(event: Any) -> None:
            if getattr(event, "phase", "end") != "end":
                return
            pos = np.asarray(self.gizmo.position, dtype=float) if self.gizmo else None
            if pos is not None:
                self.guarded(self.add_edit, {"op": "move", "node": node, "position": pos.tolist()})

    def _on_node_click(self, event: Any) -> None:
        idx = event.instance_index
        if idx is None:
            return
        self.guarded(self.select_node, int(idx))

    def _on_crossing_click(self, event: Any) -> None:
        idx = event.instance_index
        if idx is None:
            return
        op = self.panels.crossing_action()
        self.guarded(self.add_edit, {"op": op, "crossing": int(idx)})

    def select_node(self, idx: int | None) -> None:
        with self.lock:
            self.selected_node = idx
            self.panels.refresh_fix(self)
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
            self.panels.refresh_fix(self)
            self.redraw_skeleton()

    def undo(self) -> None:
        with self.lock:
            if self.pending:
                self.redo_stack.append(self.pending.pop())
                self.selected_node = None
                self.panels.refresh_fix(self)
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
                self.panels.refresh_fix(self)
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
        self.service.restore_revision(self.demo_id, number, latest, self.panels.author())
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
                out = self.service.submit_corrections(
                    self.demo_id, base, self.panels.author(), edits
                )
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
            self.panels.refresh_fix(self)
            job = self.service.jobs.get(out["job"]) if out.get("job") else None
            if job is not None:
                self.panels.watch_job(job, "playback")
            self.notify("Saved", f"revision {out['revision']} of {self.demo_id}")

    def set_review(self, state: str) -> None:
        self.require_write()
        self.service.set_review(self.demo_id, state, self.panels.author())

    # ------------------------------------------------------------------ service events
    def on_event(self, event: Event) -> None:
        if self.closed:
            return
        try:
            if event.kind in ("review", "revision"):
                self.panels.refresh_demo_list(self)
            if event.demo_id != self.demo_id:
                return
            with self.lock:
                if event.kind == "revision":
                    if self.follow_latest and not self.pending:
                        self._load_skeleton(None)
                        self._load_playback()
                        self.show_frame(self.frame)
                    elif self.pending and event.data.get("revision") != self.view_revision:
                        self.notify(
                            "Demo changed",
                            f"{event.data.get('author')} saved revision "
                            f"{event.data.get('revision')}; applying yours will conflict",
                        )
                    self.panels.refresh_fix(self)
                elif event.kind == "playback":
                    if self.base_skel is None:  # processing just made the perception
                        self.open_demo(self.demo_id)
                    elif event.data.get("revision") == self.playback_key:
                        self._load_playback()
                        self.panels.on_playback_ready(self)
                        self.show_frame(min(self.frame, self.n_frames - 1))
                elif event.kind == "review":
                    self.panels.refresh_fix(self)
        except Exception:
            traceback.print_exc()

    # ------------------------------------------------------------------ frames
    def human_chunk(self, t: int) -> np.ndarray:
        """actions[t : t+k] = poses[t+1 : t+k+1], padded with the last pose."""
        idx = np.minimum(np.arange(t + 1, t + 1 + CHUNK), self.n_frames - 1)
        return self.poses[idx]

    def frame_state(self, t: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Rope particles, gripper poses (2,7) and openness (2,) at frame t."""
        if self.live:
            return self._live_state(t)
        pb = self.playback
        if pb is not None:
            t = min(t, len(pb.particles) - 1)
            return pb.particles[t], pb.gripper_poses[t], pb.openness[t]
        skel = self.preview
        if skel is not None and self.playback_key is not None:
            parts = self.service.skeleton(self.demo_id, self.playback_key).particles
        else:
            parts = initial_particles(self.service.demo(self.demo_id))
        g = self.poses[t]
        return parts, np.stack([g[0:7], g[8:15]]), np.array([g[7], g[15]])

    def _live_state(self, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Run the XPBD sim in the server frame by frame (restarts when scrubbed backwards)."""
        if self._live_sim is None or t < self._live_frame or t > self._live_frame + 30:
            from core.sim.rope import RopeSim

            demo = self.service.demo(self.demo_id)
            p0 = self.service.skeleton(self.demo_id, self.playback_key).particles
            sim = RopeSim(p0, demo.rope_params())
            sim.settle(0.5)
            self._live_sim, self._live_frame = sim, -1
            t_start = 0
        else:
            t_start = self._live_frame + 1
        for k in range(t_start, t + 1):
            self._live_sim.step(self.poses[k])
        self._live_frame = max(self._live_frame, t)
        gs = self._live_sim.gripper_state()
        return self._live_sim.particles(), gs.poses, gs.openness

    def show_frame(self, t: int) -> float:
        """Update rope, grippers, chunks and plot cursor together; returns server ms."""
        if self.demo_id is None or self.poses is None:
            return 0.0
        t0 = time.perf_counter()
        with self.lock:
            t = int(min(max(t, 0), self.n_frames - 1))
            self.frame = t
            particles, gposes, openness = self.frame_state(t)
            chunks: dict[str, np.ndarray | None] = {"human": self.human_chunk(t)}
            for variant in ("particles", "vision"):
                s = self.series.get(variant)
                chunks[variant] = None if s is None else s.chunk_at(t)
            with self.client.atomic():
                self.layers.update_frame(particles, gposes, openness, chunks)
                self.panels.on_frame(self, t)
        ms = (time.perf_counter() - t0) * 1000.0
        self.frame_ms.append(ms)
        return ms

    # ------------------------------------------------------------------ play
    def set_playing(self, playing: bool) -> None:
        with self.lock:
            if playing and not self.playing:
                self.playing = True
                self._play_thread = threading.Thread(
                    target=self._play_loop, name="inspector-play", daemon=True
                )
                self._play_thread.start()
            elif not playing:
                self.playing = False

    def stop_playing(self) -> None:
        self.playing = False
        th = self._play_thread
        if th is not None and th is not threading.current_thread():
            th.join(timeout=2.0)
        self._play_thread = None

    def _play_loop(self) -> None:
        next_time = time.perf_counter()
        while self.playing and not self.closed:
            t = self.frame + 1
            if t >= self.n_frames:
                t = 0
                self._live_sim = None if self.live else self._live_sim
            self.panels.set_frame_slider(t)  # runs show_frame through the slider callback
            next_time += 1.0 / (FPS * max(self.speed, 0.05))
            delay = next_time - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                next_time = time.perf_counter()  # fell behind: do not try to catch up
        self.panels.on_play_state(self)

    def step(self, delta: int) -> None:
        self.set_playing(False)
        self.panels.set_frame_slider(int(np.clip(self.frame + delta, 0, self.n_frames - 1)))

    # ------------------------------------------------------------------ compare
    def select_run(self, variant: str, run: str | None) -> None:
        from app.server import compare

        with self.lock:
            self.runs[variant] = run
            self.series[variant] = None
            self.panels.refresh_runs()
            if not run or self.demo_id is None:
                self.panels.on_series(self)
                self.show_frame(self.frame)
                return
            job = compare.series_job(self.service, run, self.demo_id, self.view_revision)
            demo_id = self.demo_id

            def show(series: Any) -> None:
                with self.lock:
                    if self.demo_id != demo_id or self.runs[variant] != run:
                        return  # the person moved on
                    current = self.series.get(variant)
                    if current is not None and current.done >= series.done:
                        return
                    self.series[variant] = series
                    self.panels.on_series(self)
                    self.show_frame(self.frame)

            def done(j: Any) -> None:
                if j.state == "done":
                    show(j.result)

            self.panels.watch_job(
                job, f"{variant} chunks", on_done=done, on_partial=lambda j: show(j.partial)
            )

    def rollout(self, variant: str) -> None:
        """Run the chosen policy's chunk at the current frame open-loop; show the ghost rope."""
        from app.server import compare

        with self.lock:
            s = self.series.get(variant)
            if s is None:
                raise EditError(f"pick a {variant} run first (its chunks are not computed)")
            t = self.frame
            particles, _, _ = self.frame_state(t)
            chunk = s.chunk_at(t)
            if chunk is None:
                raise EditError(f"the {variant} chunk at frame {t} is not computed yet")
            demo = self.service.demo(self.demo_id)

        def work(progress: Any) -> Any:
            return compare.rollout(particles, self.poses[t], chunk, demo.rope_params(), progress)

        job = self.service.jobs.submit("rollout", f"rollout:{id(self)}", work)

        def done(j: Any) -> None:
            if j.state == "done":
                self.ghost = j.result
                with self.client.atomic():
                    self.layers.set_ghost(self.ghost)
                self.panels.on_rollout(self, variant, t, j.result)

        self.panels.watch_job(job, "rollout", on_done=done)

    def close(self) -> None:
        self.closed = True
        self.stop_playing()
