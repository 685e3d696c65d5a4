"""The viser half of the inspector: one `ClientSession` per connected tab, events routed to them.

`start_inspector` runs viser and the REST API (uvicorn in a thread) in one process and returns
a handle with both URLs; `ropetwin serve` calls it and waits for Ctrl-C.
"""

from __future__ import annotations

import queue
import secrets
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.server.service import Event, InspectorService

LOOPBACK = ("127.0.0.1", "localhost", "::1")


class Inspector:
    """Owns the viser server and the per-tab sessions over one InspectorService."""

    def __init__(
        self,
        service: InspectorService,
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
        self.sessions: dict[int, Any] = {}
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
        from app.server.client_session import ClientSession

        try:
            session = ClientSession(self, client)
        except Exception:
            traceback.print_exc()
            return
        with self._lock:
            self.sessions[client.client_id] = session

    def _on_disconnect(self, client: Any) -> None:
        with self._lock:
            session = self.sessions.pop(client.client_id, None)
        if session is not None:
            session.close()
            session.panels.close()

    def _dispatch(self) -> None:
        while True:
            event = self._events.get()
            try:
                if event is None:
                    return
                with self._lock:
                    sessions = list(self.sessions.values())
                for s in sessions:
                    s.on_event(event)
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

    def session_for(self, client_id: int) -> Any:
        with self._lock:
            return self.sessions.get(client_id)

    def wait_for_sessions(self, n: int = 1, timeout: float = 30.0) -> list[Any]:
        """Block until n tabs are connected (used by tests and the benchmark)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                if len(self.sessions) >= n:
                    return list(self.sessions.values())
            time.sleep(0.05)
        raise TimeoutError(f"{n} client(s) did not connect within {timeout} s")

    def stop(self) -> None:
        self.service.remove_listener(self._events.put)
        self._events.put(None)
        with self._lock:
            sessions = list(self.sessions.values())
        for s in sessions:
            s.close()
        self.server.stop()


GENERATE_TOKEN = "generate"


def write_token(host: str, token: str | None) -> str | None:
    """The write token: the given one, a fresh random one for `--token generate`, none on
    loopback. Binding off loopback without one is refused (anyone on the network could write)."""
    if token == GENERATE_TOKEN:
        return secrets.token_urlsafe(16)
    if token:
        return token
    if host in LOOPBACK:
        return None
    raise ValueError(
        f"refusing to serve on {host} without a write token: anyone who can reach it could "
        "change the dataset; pass --token T, or --token generate for a random one (printed)"
    )


@dataclass
class RunningInspector:
    """What `start_inspector` started: both servers, their URLs and the write token."""

    inspector: Inspector
    service: InspectorService
    uvicorn_server: Any
    api_thread: threading.Thread
    viser_url: str
    api_url: str
    token: str | None

    def stop(self) -> None:
        self.uvicorn_server.should_exit = True
        self.api_thread.join(timeout=10)
        self.inspector.stop()


def start_inspector(
    dataset: str | Path,
    host: str = "127.0.0.1",
    port: int = 8080,
    api_port: int = 8081,
    token: str | None = None,
    export_root: str | Path | None = None,
) -> RunningInspector:
    """Start viser + FastAPI on one dataset; a non-loopback bind needs a write token
    (ValueError before anything binds without one).

    REST exports may only write inside `export_root` (default: `exports/` beside the dataset).
    """
    import socket

    import uvicorn

    from app.server.rest import create_api

    token = write_token(host, token)
    service = InspectorService(dataset)
    inspector = Inspector(service, host=host, port=port, token=token)
    if export_root is None:
        export_root = Path(dataset).resolve().parent / "exports"
    api = create_api(service, token=token, export_root=export_root)
    # Bind the API socket ourselves so a busy port fails loudly here, and port 0 works.
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, api_port))
    except OSError as exc:
        inspector.stop()
        raise OSError(f"cannot bind the REST API to {host}:{api_port}: {exc}") from exc
    sock.listen(64)
    actual_api_port = sock.getsockname()[1]
    config = uvicorn.Config(api, log_level="warning", lifespan="off", access_log=False)
    userver = uvicorn.Server(config)
    thread = threading.Thread(
        target=userver.run, kwargs={"sockets": [sock]}, name="inspector-api", daemon=True
    )
    thread.start()
    end = time.monotonic() + 15
    while not userver.started and time.monotonic() < end and thread.is_alive():
        time.sleep(0.02)
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    return RunningInspector(
        inspector=inspector,
        service=service,
        uvicorn_server=userver,
        api_thread=thread,
        viser_url=f"http://{shown}:{inspector.server.get_port()}",
        api_url=f"http://{shown}:{actual_api_port}",
        token=token,
    )
