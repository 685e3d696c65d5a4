"""A tab's rope-parameter and drift actions: switch the rope's parameter version, fit it, and
what the Drift view shows (the wrist camera with the twin over it, the later snapshot's rope
in the scene, nominal vs fitted vs re-grounded drift). Mixed into `Tab`."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

SNAPSHOT_NODE = "/drift/later_snapshot"
SNAPSHOT_WINDOW = 5  # frames around a later snapshot at which its rope is shown


def overlay(view: dict[str, np.ndarray]) -> np.ndarray:
    """The wrist image with the rope pixels seen (green), the twin's rope projected (red; both:
    yellow) and the twin's grippers (blue) blended over it."""
    img = view["rgb"].astype(np.float32)
    seen, twin = view["seen"], view["twin_rope"]
    grip = view.get("twin_gripper")
    colour = np.zeros_like(img)
    colour[seen & ~twin] = (40, 220, 60)
    colour[twin & ~seen] = (235, 40, 40)
    colour[twin & seen] = (250, 220, 40)
    mask = seen | twin
    if grip is not None:
        colour[grip & ~mask] = (60, 90, 240)
        mask = mask | grip
    img[mask] = 0.35 * img[mask] + 0.65 * colour[mask]
    return img.clip(0, 255).astype(np.uint8)


class FidelityActions:
    """Rope versions, the fit job and the Drift view's data, for the Rope and Drift panels."""

    drift_camera: str | None = None
    drift_variants: dict[str, Any] | None = None
    _snap_ropes: dict[int, np.ndarray] | None = None
    _snap_handle: Any = None
    _snap_shown: int | None = -1  # the later snapshot whose rope the scene shows (-1: unknown)
    _wrist_req: tuple[str, int, str | None] | None = None
    _wrist_thread: threading.Thread | None = None

    # ------------------------------------------------------------------ rope parameters
    def rope_id(self) -> str | None:
        d = self.demo_detail()
        return None if d is None else d["rope"]

    def rope_info(self) -> dict[str, Any] | None:
        rope = self.rope_id()
        return None if rope is None else self.service.rope_info(rope)

    def switch_rope_version(self, number: int) -> None:
        """Make version `number` of the open demo's rope current (playbacks are rebuilt)."""
        self.require_write()
        rope = self.rope_id()
        if rope is None:
            return
        self.service.set_rope_version(rope, number)
        self.drift_variants = None
        self._emit("rope")

    def fit_rope(self, budget: int) -> None:
        """Fit the open demo's rope on its train demos in the background."""
        self.require_write()
        rope = self.rope_id()
        if rope is None:
            return
        job = self.service.fit_rope_job(rope, budget=int(budget))

        def done(j: Any) -> None:
            if j.state == "done":
                self.notify("Rope fitted", f"{rope}: version {j.result['version']} is current")
            self.drift_variants = None
            self._emit("rope")

        self.jobs.watch(job, "fit rope", on_done=done)

    # ------------------------------------------------------------------ drift
    def drift_doc(self) -> dict[str, Any] | None:
        return None if self.demo_id is None else self.service.drift(self.demo_id)

    def drift_rows(self) -> list[dict[str, Any]]:
        return self.service.drift_rows()

    def wrist_cameras(self) -> list[str]:
        return [] if self.demo_id is None else self.service.wrist_cameras(self.demo_id)

    def set_drift_camera(self, camera: str) -> None:
        self.drift_camera = camera
        self.request_wrist_view(self.frame)

    def request_wrist_view(self, t: int) -> None:
        """Ask for the wrist image at frame t; made in one worker thread, latest request
        first, so scrubbing never waits for it ("wrist" is emitted with the image)."""
        if self.demo_id is None:
            return
        with self.lock:
            self._wrist_req = (self.demo_id, int(t), self.drift_camera)
            if self._wrist_thread is not None and self._wrist_thread.is_alive():
                return
            self._wrist_thread = threading.Thread(target=self._wrist_worker, daemon=True)
            self._wrist_thread.start()

    def _wrist_worker(self) -> None:
        while not self.closed:
            with self.lock:
                req, self._wrist_req = self._wrist_req, None
            if req is None:
                return
            demo_id, t, cam = req
            try:
                view = self.service.wrist_view(demo_id, cam or "", t)
            except Exception as exc:  # no calibration, no playback yet: say so in the panel
                self._emit("wrist", None, str(exc))
                continue
            if demo_id == self.demo_id:
                self._emit("wrist", {"image": overlay(view), "frame": t, **view}, "")

    def show_later_snapshot(self, t: int) -> int | None:
        """Show the rope perceived in the later snapshot nearest frame t (within a few frames)
        in the scene beside the twin; returns its frame (None: none near)."""
        if self.demo_id is None:
            return None
        if self._snap_ropes is None:
            self._snap_ropes = self.service.later_snapshot_ropes(self.demo_id)
        near = [f for f in self._snap_ropes if abs(f - t) <= SNAPSHOT_WINDOW]
        f = min(near, key=lambda x: abs(x - t)) if near else None
        if f == self._snap_shown:
            return f
        self._snap_shown = f
        if f is None:
            if self._snap_handle is not None:
                self._snap_handle.visible = False
            return None
        pts = np.asarray(self._snap_ropes[f], np.float32)
        colours = np.tile(np.array([[40, 200, 60]], np.uint8), (len(pts), 1))
        self._snap_handle = self.client.scene.add_point_cloud(
            SNAPSHOT_NODE, pts, colours, point_size=0.008, precision="float32", visible=True
        )
        return f

    def compare_drift(self) -> None:
        """Nominal vs fitted vs re-grounded twin of the open demo, in the background."""
        if self.demo_id is None:
            return
        job = self.service.drift_variants_job(self.demo_id)
        demo_id = self.demo_id

        def done(j: Any) -> None:
            if j.state == "done" and demo_id == self.demo_id:
                self.drift_variants = j.result
                self._emit("drift")

        self.jobs.watch(job, "drift: nominal vs fitted vs re-grounded", on_done=done)

    def _drift_demo_opened(self) -> None:
        self._snap_ropes = None
        self._snap_shown = -1
        if self._snap_handle is not None:
            self._snap_handle.visible = False
        self.drift_variants = None
