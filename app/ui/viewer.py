"""The viser half of the inspector: the viser server, one `Tab` per connected browser tab, and
the service's events handed to the tabs on one thread (app.launch starts it beside REST).
"""

from __future__ import annotations

import queue
import threading
import time
import traceback
from typing import Any

from app.server.service import Event
from app.ui.actions import InspectorActions
from app.ui.tab import Tab


class Viewer:
    """Owns the viser server and the per-tab `Tab`s over one service."""

    def __init__(
        self,
        service: InspectorActions,
        host: str = "127.0.0.1",
        port: int = 8080,
        token: str | None = None,
    ):
        import viser

        self.service = service
        self.token = token  # when set, a tab must be given it before it may save anything
        self.server = viser.ViserServer(host=host, port=port, label="ropetwin", verbose=False)
        self.server.scene.set_up_direction("+z")
        cam = self.server.initial_camera
        cam.position = (0.0, -0.75, 0.65)
        cam.look_at = (0.0, 0.0, 0.0)
        cam.up = (0.0, 0.0, 1.0)
        cam.near = 0.005
        self.tabs: dict[int, Tab] = {}
        self._lock = threading.Lock()
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        # Service events (e.g. a REST correction) are handed to the tabs on one worker thread,
        # so the request that caused them never waits for the browsers.
        self._events: queue.Queue[Event | None] = queue.Queue()
        self._event_thread = threading.Thread(
            target=self._dispatch, name="inspector-events", daemon=True
        )
        self._event_thread.start()
        service.add_listener(self._events.put)

    def _on_connect(self, client: Any) -> None:
        try:
            tab = Tab(self.service, client, token=self.token)
        except Exception:
            traceback.print_exc()
            return
        with self._lock:
            self.tabs[client.client_id] = tab

    def _on_disconnect(self, client: Any) -> None:
        with self._lock:
            tab = self.tabs.pop(client.client_id, None)
        if tab is not None:
            tab.close()

    def _dispatch(self) -> None:
        while True:
            event = self._events.get()
            try:
                if event is None:
                    return
                with self._lock:
                    tabs = list(self.tabs.values())
                for tab in tabs:
                    tab.on_event(event)
            finally:
                self._events.task_done()

    def idle(self, timeout: float = 10.0) -> bool:
        """Wait until every queued event reached the tabs (tests, benchmark)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self._events.unfinished_tasks == 0:
                return True
            time.sleep(0.02)
        return False

    def tab_for(self, client_id: int) -> Tab | None:
        with self._lock:
            return self.tabs.get(client_id)

    def wait_for_tabs(self, n: int = 1, timeout: float = 30.0) -> list[Tab]:
        """Block until n tabs are connected (used by tests and the benchmark)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                if len(self.tabs) >= n:
                    return list(self.tabs.values())
            time.sleep(0.05)
        raise TimeoutError(f"{n} client(s) did not connect within {timeout} s")

    def stop(self) -> None:
        self.service.remove_listener(self._events.put)
        self._events.put(None)
        with self._lock:
            tabs = list(self.tabs.values())
        for tab in tabs:
            tab.close()
        self.server.stop()
