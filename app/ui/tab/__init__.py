"""One browser tab: which demo, revision and frame it shows, its pending edits, its actions.

Every tab gets its own scene and panels (client.scene / client.gui), so two tabs can show two
demos or two policies independently. Edits are kept pending (undo/redo) until "Apply" saves
them as a new revision through the service; other tabs hear of it through the service's
events. The panels call the tab's actions (`TabActions`) and redraw when it says a topic
changed (`watch`): the tab never reaches into a panel, a panel never into the tab's state.
"""

from __future__ import annotations

import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from app.server.compare import human_chunk
from app.server.service import RAW, Event, NotFoundError
from app.server.streaming import PartialPlayback
from app.ui.actions import InspectorActions
from app.ui.jobwatch import JobWatch
from app.ui.panels import build_panels
from app.ui.scene import SceneLayers
from app.ui.tab.comparing import CompareActions
from app.ui.tab.editing import EditingActions
from app.ui.tab.exporting import ExportActions
from app.ui.tab.fidelity import FidelityActions
from app.ui.tab.playing import PlayingActions
from core.annotate.edit import EditableSkeleton
from core.data.conventions import DEFAULT_CHUNK_SIZE
from core.data.errors import DemoFormatError
from core.policy.configuration_act import VARIANTS

TOPICS = (
    "demos",  # the demo list changed (a review or a revision somewhere)
    "demo",  # another demo was opened
    "fix",  # skeleton, pending edits, revision or review of the open demo
    "frame",  # (t): the scene shows frame t (inside the frame's atomic update)
    "playback",  # the playback of the viewed revision arrived (the frame count may change)
    "building",  # the viewed revision's playback is being simulated: more of its frames came
    # (`building` = (simulated, in all), `n_frames` counts those shown) or its simulation began
    "runs",  # the runs to pick from or the picked runs
    "series",  # a chunk series arrived or grew
    "rollout",  # (message): a rollout finished
    "export",  # (out): an export started
    "progress",  # (job, label, jobs left): a watched job moved or ended
    "rope",  # the open demo's rope parameters: a version was switched or fitted
    "drift",  # nominal vs fitted vs re-grounded drift of the open demo arrived
    "wrist",  # (view | None, error): the Drift view's wrist image at a frame arrived
    "problem",  # the open demo cannot be shown (or can again): see `Tab.problem`
)


class Tab(EditingActions, PlayingActions, CompareActions, ExportActions, FidelityActions):
    """State machine behind one tab's panels; all public methods are safe from any thread."""

    def __init__(self, service: InspectorActions, client: Any, token: str | None = None) -> None:
        self.service = service
        self.client = client
        self.lock = threading.RLock()
        self.layers = SceneLayers(client.scene)
        self._watchers: dict[str, list[Callable[..., None]]] = {t: [] for t in TOPICS}
        self._token = token  # when set, the tab may save only once it was given it
        self.needs_token = token is not None
        self.write_ok = token is None
        self.author = "anonymous"
        self.crossing_op = "flip"  # what a click on a crossing marker adds
        self.demo_id: str | None = None
        # Why the open demo cannot be shown: {"state": "processing" | "failed", "error": str
        # | None}; None once it shows. The header keeps it (a toast closes after 6 s).
        self.problem: dict[str, Any] | None = None
        self.follow_latest = True
        self.view_revision: int | None = None  # revision the skeleton came from
        self.view_raw = False  # showing the raw perception although revisions exist
        self.base_skel: EditableSkeleton | None = None
        self.pending: list[dict[str, Any]] = []
        self.redo_stack: list[dict[str, Any]] = []
        self.applied_undo: list[int | None] = []  # revisions to go back to
        self.applied_redo: list[int] = []
        self.selected_node: int | None = None
        self.poses: np.ndarray | None = None
        self.playback: Any = None
        self.playback_revision: int | None = None
        # (frames simulated, frames in all) while the viewed revision's playback is simulated:
        # `playback` then holds the frames so far and `n_frames` counts them; None once whole
        self.building: tuple[int, int] | None = None
        self.n_frames = 1
        self.frame = 0
        self.frame_wanted = 0  # the frame last asked for (shown once the playback reaches it)
        self.playing = False
        self.speed = 1.0
        self.live = False
        self.live_sim: Any = None  # app.server.live.LiveSim while Live is on
        self._play_thread: threading.Thread | None = None
        self.frame_ms: deque[float] = deque(maxlen=120)
        self.runs: dict[str, str | None] = dict.fromkeys(VARIANTS)
        self.run_k: dict[str, int | None] = dict.fromkeys(VARIANTS)  # their k
        self.series: dict[str, Any] = dict.fromkeys(VARIANTS)
        self.ghost: np.ndarray | None = None
        self.drift_variants: dict[str, Any] | None = None  # nominal / fitted / re-grounded
        self.closed = False
        self._camera_target: np.ndarray | None = None  # where to aim once the browser reports
        self._camera_hooked = False
        self.jobs = JobWatch(self._job_progress, lambda t, m: self.notify(t, m, error=True))
        self.panels = build_panels(client.gui, self)
        service.add_job_listener(self.jobs.on_job)
        demos = service.list_demos()
        if demos:
            self.open_demo(demos[0]["id"])

    # ------------------------------------------------------------------ panels hear
    def watch(self, topic: str, fn: Callable[..., None]) -> None:
        """Call `fn(*args)` whenever `topic` (one of TOPICS) changes."""
        self._watchers[topic].append(fn)

    def _emit(self, topic: str, *args: Any) -> None:
        for fn in self._watchers[topic]:
            fn(*args)

    def _job_progress(self, job: Any, label: str, left: int) -> None:
        self._emit("progress", job, label, left)

    # ------------------------------------------------------------------ panels read
    @property
    def preview(self) -> EditableSkeleton | None:
        """The skeleton as shown: the revision's plus the pending edits."""
        if self.base_skel is None:
            return None
        return self.base_skel.apply_all(self.pending)

    @property
    def gizmo(self) -> Any:
        return self.layers.gizmo

    @property
    def rope_colour(self) -> tuple[int, int, int]:
        return getattr(self.layers, "rope_colour", (217, 51, 38))

    @property
    def chunk_size(self) -> int:
        """k of the chunks shown: the picked run's own chunk length, else the default."""
        for variant, s in self.series.items():
            if s is not None:
                return s.chunk_size
            if self.run_k.get(variant):
                return int(self.run_k[variant])
        return DEFAULT_CHUNK_SIZE

    def demo_rows(self) -> list[dict[str, Any]]:
        return self.service.list_demos()

    def demo_detail(self) -> dict[str, Any] | None:
        return None if self.demo_id is None else self.service.demo_detail(self.demo_id)

    def revision_rows(self) -> list[dict[str, Any]]:
        return [] if self.demo_id is None else self.service.revisions(self.demo_id)

    def run_rows(self) -> list[dict[str, Any]]:
        return self.service.list_runs()

    @property
    def dataset_path(self) -> Path:
        return self.service.path

    def export_defaults(self) -> tuple[list[str], str, Path | None]:
        """The dataset's splits, the default output folder's name and the export root it is
        taken in (None: any folder)."""
        path = self.service.path
        return self.service.splits() or ["train"], f"{path.name}-npz", self.service.export_root

    # ------------------------------------------------------------------ helpers
    def notify(self, title: str, body: str = "", error: bool = False) -> None:
        try:
            self.client.add_notification(
                title, body, auto_close_seconds=6.0, color="red" if error else None
            )
        except Exception:
            pass

    def guarded(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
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

        expected = self._token
        self.write_ok = expected is None or secrets.compare_digest(str(token), expected)
        return self.write_ok

    def require_write(self) -> None:
        """Saving needs the token on a protected server, as REST writes do."""
        if not self.write_ok:
            raise PermissionError("this server needs its write token: enter it under 'Write token'")

    def set_author(self, author: str) -> None:
        self.author = (author or "").strip() or "anonymous"

    def set_crossing_click(self, op: str) -> None:
        self.crossing_op = op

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
            self.series = dict.fromkeys(VARIANTS)
            self.live_sim = None
            self._drift_demo_opened()
            params = demo.rope_params()
            self.poses = demo.poses()
            self.n_frames = len(self.poses)
            self.playback = None
            self.building = None
            self.problem = None
            try:
                res = self.service.perception(demo_id)
            except DemoFormatError as exc:  # a broken derived file: say so, show nothing
                self.base_skel, self.view_revision = None, None
                self.layers.clear_demo()
                self.problem = {"state": "failed", "error": str(exc), "force": True}
                self._emit("demo")
                self._emit("problem")
                return
            centre = self._draw_demo(res, params)
            self._load_skeleton(revision)
            if self.base_skel is None:  # nothing to show yet: an empty scene, and why
                self.layers.clear_demo()
                self._emit("demo")
                self.process_demo()
                return
            self._emit("problem")
            self._load_playback()
            self.frame = 0
            self._emit("demo")
            self._look_at(centre)
            self.show_frame(0)
            for variant, run in self.runs.items():
                if run:
                    self.select_run(variant, run)

    def _draw_demo(self, res: Any, params: Any) -> np.ndarray:
        """The demo's static scene (cloud, table, rope and gripper meshes); returns its centre."""
        from core.sim.gripper import gripper_boxes

        with self.client.atomic():
            if res is not None and len(res.cloud.points):
                self.layers.set_cloud(res.cloud.points, res.cloud.colours)
                centre = np.median(res.cloud.points, axis=0)
            else:
                self.layers.set_cloud(np.zeros((0, 3)), np.zeros((0, 3)))
                centre = self.poses[0, :3]
            self.layers.set_table(centre, 1.2)
            self.layers.set_rope_geometry(params.n_particles, params.radius, params.colour)
            self.layers.set_gripper_meshes(gripper_boxes)
            self.layers.set_ghost(None)
        return centre

    def _look_at(self, centre: np.ndarray) -> None:
        """Point the browser's camera at `centre`; before the browser has reported its camera
        (viser cannot set one it has not heard of), on its first report instead."""
        self._camera_target = np.asarray(centre, dtype=np.float64)
        if not self._camera_hooked:
            self._camera_hooked = True
            self.client.camera.on_update(lambda _cam: self._aim_camera())
        self._aim_camera()

    def _aim_camera(self) -> None:
        centre = self._camera_target
        if centre is None:
            return
        try:
            cam = self.client.camera
            # position first: setting it moves look_at along with it.
            cam.position = (float(centre[0]), float(centre[1]) - 0.3, 0.6)
            cam.look_at = tuple(float(v) for v in (centre[0], centre[1], 0.0))
            cam.up_direction = (0.0, 0.0, 1.0)
        except Exception:  # not reported yet (the on_update hook aims it then), or client gone
            return
        self._camera_target = None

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
            self.layers.clear_demo()
            self.problem = {"state": "failed", "error": str(exc)}
            self._emit("problem")
            return
        self.base_skel = view.skeleton
        self.view_revision = view.revision
        self.redraw_skeleton()

    def _load_playback(self) -> None:
        """Show the viewed revision's playback; while it is being simulated, its frames as they
        arrive (the rebuild job's partials), the initial rope before the first one."""
        rev = self.playback_key
        pb = self.service.playback(self.demo_id, rev)
        if pb is not None:
            self.playback, self.playback_revision, self.building = pb, rev, None
            self.n_frames = min(len(pb.particles), len(self.poses))
            return
        if self.building is None or self.playback_revision != rev:  # else: keep what arrived
            self.playback, self.playback_revision = None, rev
            self.building = (0, len(self.poses))
            self.n_frames = len(self.poses)
            self._emit("building")
        latest = self.service.latest_revision_number(self.demo_id)
        job = self.service.rebuild_playback(self.demo_id, None if rev == latest else rev)
        demo_id = self.demo_id

        def failed(j: Any) -> None:
            with self.lock:
                if j.state != "failed" or self.demo_id != demo_id or self.playback_key != rev:
                    return
                if self.building is not None:  # back to the initial rope (the error is shown)
                    self.playback, self.building = None, None
                    self.n_frames = len(self.poses)
                    self._emit("building")
                    self.show_frame(self.frame_wanted)

        self.jobs.watch(
            job, "playback", on_done=failed, on_partial=lambda j: self._show_partial(j.partial)
        )

    def _show_partial(self, part: Any) -> None:
        """Show a rebuild's frames so far if they are of the viewed revision and more than shown."""
        if not isinstance(part, PartialPlayback):
            return
        with self.lock:
            if part.demo_id != self.demo_id or part.revision != self.playback_key:
                return
            if self.playback_revision == part.revision and self.playback is not None:
                if self.building is None or self.building[0] >= part.done:
                    return  # the whole playback, or as much of it, is shown already
            self.playback, self.playback_revision = part.playback, part.revision
            self.n_frames = max(min(part.done, len(self.poses)), 1)
            self.building = None if part.complete else (part.done, part.total)
            self._emit("building")  # the Scrub range first: the frame is shown before the
            self.show_frame(self.frame_wanted)  # panels that redraw for a whole playback
            if part.complete:
                self._emit("playback")

    def process_demo(self) -> None:
        """Perceive the open demo and play it back in the background (core.pipeline): what
        shows a demo without results, and the step after its broken input file is replaced.
        On success the playback event opens the demo; on failure `problem` keeps the error."""
        demo_id = self.demo_id
        if demo_id is None:
            return
        self.problem = {"state": "processing", "error": None}
        self._emit("problem")
        job = self.service.rebuild_playback(demo_id)

        def done(j: Any) -> None:
            if j.state == "failed" and self.demo_id == demo_id and self.base_skel is None:
                self.problem = {"state": "failed", "error": j.error}
                self._emit("problem")

        self.jobs.watch(job, f"processing {demo_id}", on_done=done)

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
            self._emit("fix")
            self.show_frame(self.frame_wanted)

    # ------------------------------------------------------------------ service events
    def on_event(self, event: Event) -> None:
        if self.closed:
            return
        try:
            if event.kind in ("review", "revision"):
                self._emit("demos")
            if event.demo_id != self.demo_id:
                return
            with self.lock:
                if event.kind == "revision":
                    self._on_revision(event)
                elif event.kind == "playback":
                    if self.base_skel is None:  # processing just made the perception
                        self.open_demo(self.demo_id)
                    elif event.data.get("revision") == self.playback_key:
                        whole = self.playback if self.building is None else None
                        self._load_playback()
                        if whole is not None and self.playback is whole:
                            return  # the rebuild's last partial showed it whole already
                        self._emit("playback")
                        self.show_frame(min(self.frame_wanted, self.n_frames - 1))
                elif event.kind == "review":
                    self._emit("fix")
        except Exception:
            traceback.print_exc()

    def _on_revision(self, event: Event) -> None:
        if self.follow_latest and not self.pending:
            self._load_skeleton(None)
            self._load_playback()
            self.show_frame(self.frame_wanted)
        elif self.pending and event.data.get("revision") != self.view_revision:
            self.notify(
                "Demo changed",
                f"{event.data.get('author')} saved revision "
                f"{event.data.get('revision')}; applying yours will conflict",
            )
        self._emit("fix")

    # ------------------------------------------------------------------ frames
    def human_chunk(self, t: int) -> np.ndarray:
        """The human's chunk from frame t (k = the shown runs' chunk length)."""
        end = self.n_frames if self.building is None else self.building[1]
        return human_chunk(self.poses[:end], t, self.chunk_size)

    def frame_state(self, t: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """Rope particles, gripper poses (2,7) and openness (2,) at frame t."""
        if self.live:
            if self.live_sim is None:
                self.live_sim = self.service.live_sim(self.demo_id, self.playback_key)
            return self.live_sim.state_at(t)
        pb = self.playback
        if pb is not None:
            t = min(t, len(pb.particles) - 1)
            return pb.particles[t], pb.gripper_poses[t], pb.openness[t]
        skel = self.preview
        if skel is not None and self.playback_key is not None:
            parts = self.service.skeleton(self.demo_id, self.playback_key).particles
        else:
            parts = self.service.initial_particles(self.demo_id)
        g = self.poses[t]
        return parts, np.stack([g[0:7], g[8:15]]), np.array([g[7], g[15]])

    def show_frame(self, t: int) -> float:
        """Update rope, grippers, chunks and plot cursor together; returns server ms."""
        if self.demo_id is None or self.poses is None:
            return 0.0
        if self.base_skel is None and self.playback is None:  # nothing of this demo to show
            return 0.0
        t0 = time.perf_counter()
        with self.lock:
            self.frame_wanted = int(max(t, 0))
            t = int(min(max(t, 0), self.n_frames - 1))
            self.frame = t
            particles, gposes, openness = self.frame_state(t)
            chunks: dict[str, np.ndarray | None] = {"human": self.human_chunk(t)}
            for variant in VARIANTS:
                s = self.series.get(variant)
                chunks[variant] = None if s is None else s.chunk_at(t)
            with self.client.atomic():
                self.layers.update_frame(particles, gposes, openness, chunks)
                self._emit("frame", t)
        ms = (time.perf_counter() - t0) * 1000.0
        self.frame_ms.append(ms)
        return ms

    def show_layer(self, layer: str, visible: bool) -> None:
        self.layers.set_visible(layer, visible)
        if layer == "particles" and visible:  # particles are moved only while shown
            self.guarded(self.show_frame, self.frame)

    def set_live(self, live: bool) -> None:
        """Live: step the twin in the server frame by frame instead of the cached playback."""
        with self.lock:
            self.live = bool(live)
            self.live_sim = None
        self.guarded(self.show_frame, self.frame)

    def close(self) -> None:
        self.closed = True
        self.jobs.closed = True
        self.stop_playing()
        self.service.remove_job_listener(self.jobs.on_job)
