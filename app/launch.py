"""Start the inspector: the service on one dataset, the viser viewer and the REST API (uvicorn in
a thread) in one process. `ropetwin serve`, the examples, the tests and the benchmarks all
start it here, so every one of them runs the same wiring.
"""

from __future__ import annotations

import secrets
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.server.service import InspectorService
from app.ui.viewer import Viewer

LOOPBACK = ("127.0.0.1", "localhost", "::1")
# A job ends at its next progress report; one inside a long native step (Warp's settle on a
# busy machine) can take this long to get there.
JOBS_STOP_S = 40.0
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
class Running:
    """What `launch` started: the service, the viewer, the REST server, URLs and the token."""

    service: InspectorService
    viewer: Viewer
    uvicorn_server: Any
    api_thread: threading.Thread
    viser_url: str
    api_url: str
    token: str | None

    def stop(self, jobs_timeout: float = JOBS_STOP_S) -> None:
        """Tell the background jobs to stop, stop REST and viser meanwhile, then wait for the
        jobs' threads: none may still be inside torch or Warp when the interpreter exits."""
        self.service.jobs.shutdown(timeout=0.0)  # refuse new jobs, end running ones
        self.uvicorn_server.should_exit = True
        self.api_thread.join(timeout=10)
        self.viewer.stop()
        self.service.jobs.shutdown(timeout=jobs_timeout)


def _bind(host: str, port: int) -> socket.socket:
    """The API's listening socket, bound here so a busy port fails loudly and port 0 works."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise OSError(f"cannot bind the REST API to {host}:{port}: {exc}") from exc
    sock.listen(64)
    return sock


def launch(
    dataset: str | Path,
    host: str = "127.0.0.1",
    port: int = 8080,
    api_port: int = 8081,
    token: str | None = None,
    export_root: str | Path | None = None,
) -> Running:
    """Start viser + FastAPI on one dataset; a non-loopback bind needs a write token
    (ValueError before anything binds without one).

    Exports (REST's and the Export panel's) may only write inside `export_root` (default:
    `exports/` beside the dataset).
    """
    import uvicorn

    from app.server.rest import create_api

    token = write_token(host, token)
    if export_root is None:
        export_root = Path(dataset).resolve().parent / "exports"
    service = InspectorService(dataset, export_root=export_root)
    viewer = Viewer(service, host=host, port=port, token=token)
    api = create_api(service, token=token)
    try:
        sock = _bind(host, api_port)
    except OSError:
        viewer.stop()
        raise
    config = uvicorn.Config(api, log_level="warning", lifespan="off", access_log=False)
    userver = uvicorn.Server(config)
    thread = threading.Thread(
        target=userver.run, kwargs={"sockets": [sock]}, name="inspector-api", daemon=True
    )
    thread.start()
    end = time.monotonic() + 15
    while not userver.started and time.monotonic() < end and thread.is_alive():
        time.sleep(0.02)
    # after both servers are up, so it never delays the first page: the first Apply then finds
    # its rope's sim built (core.sim.playback keeps it warm)
    service.warm_playback_sims()
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    return Running(
        service=service,
        viewer=viewer,
        uvicorn_server=userver,
        api_thread=thread,
        viser_url=f"http://{shown}:{viewer.server.get_port()}",
        api_url=f"http://{shown}:{sock.getsockname()[1]}",
        token=token,
    )
