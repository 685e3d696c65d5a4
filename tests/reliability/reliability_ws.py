"""A headless viser websocket client (what a browser tab does on the wire, without rendering).

It speaks viser 1.1.1's protocol: subprotocol `viser-v<version>`; server -> client frames are
[8-byte msgpack size][8-byte compressed size][zstd msgpack][binary buffers]; client -> server
frames are plain msgpack messages. It learns the GUI components (label -> uuid), can set a
slider or click a button like a person would, and timestamps the frame updates the inspector
sends (`frame **t**` in the frame text of the same atomic update as the rope).
"""

from __future__ import annotations

import re
import threading
import time
from dataclasses import dataclass, field
from typing import Any

FRAME_RE = re.compile(r"frame \*\*(\d+)\*\*")


def decode_frame(data: bytes) -> list[dict[str, Any]]:
    """The messages of one server -> client websocket frame."""
    import msgspec
    import zstandard

    inner_len = int.from_bytes(data[0:8], "little")
    comp_len = int.from_bytes(data[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(
        data[16 : 16 + comp_len], max_output_size=inner_len
    )
    return list(msgspec.msgpack.decode(inner)["messages"])


@dataclass
class ViserWsClient:
    """One connected tab. `frames` maps frame index -> arrival times (perf_counter)."""

    port: int
    host: str = "127.0.0.1"
    gui: dict[str, str] = field(default_factory=dict)  # label -> uuid (latest)
    state: dict[str, dict] = field(default_factory=dict)  # uuid -> props/value as last sent
    frames: dict[int, list[float]] = field(default_factory=dict)
    notifications: list[tuple[str, str]] = field(default_factory=list)
    texts: list[tuple[float, str]] = field(default_factory=list)  # (arrival, markdown) in order
    n_frames_rx: int = 0
    n_messages: int = 0
    n_bytes: int = 0
    closed: bool = False
    error: str | None = None

    def connect(self, timeout: float = 30.0) -> ViserWsClient:
        import viser
        from websockets.sync.client import connect

        self._ws = connect(
            f"ws://{self.host}:{self.port}",
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
            open_timeout=timeout,
            compression=None,
        )
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        self.send_camera()  # a browser reports its camera at once; the app waits for it
        return self

    def send_camera(self) -> None:
        import msgspec

        msg = {
            "type": "ViewerCameraMessage",
            "wxyz": [1.0, 0.0, 0.0, 0.0],
            "position": [0.0, -0.75, 0.65],
            "fov": 1.3,
            "near": 0.005,
            "far": 100.0,
            "image_height": 720,
            "image_width": 1280,
            "look_at": [0.0, 0.0, 0.0],
            "up_direction": [0.0, 0.0, 1.0],
        }
        self._ws.send(msgspec.msgpack.encode(msg))

    def _read(self) -> None:
        try:
            for data in self._ws:
                if isinstance(data, str):
                    continue
                now = time.perf_counter()
                msgs = decode_frame(data)
                with self._lock:
                    self.n_frames_rx += 1
                    self.n_bytes += len(data)
                    self.n_messages += len(msgs)
                    for m in msgs:
                        self._note(m, now)
        except Exception as exc:  # connection closed or a frame we cannot decode
            if not self.closed:
                self.error = f"{type(exc).__name__}: {exc}"

    def _note(self, m: dict[str, Any], now: float) -> None:
        props = m.get("props")
        typ = m.get("type", "")
        if isinstance(props, dict) and "uuid" in m and typ.startswith("Gui"):
            if "label" in props:
                self.gui[str(props["label"])] = m["uuid"]
            self.state[m["uuid"]] = {**props, "value": m.get("value")}
        if typ == "GuiUpdateMessage":
            upd = m.get("updates", {})
            self.state.setdefault(m.get("uuid", ""), {}).update(upd)
            content = upd.get("_markdown", upd.get("content"))
            if isinstance(content, str):
                self.texts.append((now, content))
                hit = FRAME_RE.search(content)
                if hit:
                    self.frames.setdefault(int(hit.group(1)), []).append(now)
        elif typ in ("NotificationShowMessage", "NotificationUpdateMessage"):
            self.notifications.append((str(props.get("title")), str(props.get("body"))))

    def wait_for_gui(self, label: str, timeout: float = 60.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                if label in self.gui:
                    return self.gui[label]
            if self.error:
                raise RuntimeError(self.error)
            time.sleep(0.02)
        raise TimeoutError(f"GUI element {label!r} did not arrive (have {sorted(self.gui)[:20]})")

    def prop(self, label: str, key: str) -> Any:
        """A GUI element's property as the server last set it (e.g. "options", "value")."""
        with self._lock:
            return self.state.get(self.gui.get(label, ""), {}).get(key)

    def markdown_with(self, text: str) -> str | None:
        """The content of a markdown element that contains `text` (e.g. the Fix status line)."""
        with self._lock:
            for st in self.state.values():
                content = st.get("_markdown", st.get("content"))
                if isinstance(content, str) and text in content:
                    return content
        return None

    def wait_until(self, pred: Any, what: str, timeout: float = 60.0) -> Any:
        """Poll `pred()` until it returns something truthy; TimeoutError naming `what`."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            got = pred()
            if got:
                return got
            if self.error:
                raise RuntimeError(self.error)
            time.sleep(0.005)
        raise TimeoutError(f"tab: {what} did not happen in {timeout:.0f} s")

    def text_seen(self, pattern: str, after: int = 0) -> int | None:
        """Index in `texts` of the first markdown update from `after` on matching `pattern`."""
        with self._lock:
            for i in range(after, len(self.texts)):
                if re.search(pattern, self.texts[i][1]):
                    return i
        return None

    def n_notifications(self) -> int:
        with self._lock:
            return len(self.notifications)

    def wait_new_notification(
        self, start: int, texts: tuple[str, ...], timeout: float = 60.0
    ) -> tuple[str, str]:
        """The first notification after index `start` whose title contains one of `texts`."""

        def hit() -> tuple[str, str] | None:
            with self._lock:
                for n in self.notifications[start:]:
                    if any(t in n[0] for t in texts):
                        return n
            return None

        return self.wait_until(hit, f"a notification among {texts}", timeout)

    def wait_notification(self, text: str, timeout: float = 60.0) -> tuple[str, str]:
        """The first notification whose title or body contains `text`."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                for n in self.notifications:
                    if text in n[0] or text in n[1]:
                        return n
            time.sleep(0.05)
        raise TimeoutError(f"no notification with {text!r}; got {self.notifications[-5:]}")

    def send_update(self, uuid: str, **updates: Any) -> float:
        """Send a GUI change (as the browser does when a person moves/clicks it)."""
        import msgspec

        t = time.perf_counter()
        self._ws.send(
            msgspec.msgpack.encode({"type": "GuiUpdateMessage", "uuid": uuid, "updates": updates})
        )
        return t

    def set_slider(self, label: str, value: float) -> float:
        return self.send_update(self.wait_for_gui(label), value=value)

    def click(self, label: str) -> float:
        return self.send_update(self.wait_for_gui(label), value=True)

    def first_arrival(self, frame: int, after: float) -> float | None:
        with self._lock:
            times = [x for x in self.frames.get(frame, []) if x >= after]
        return min(times) if times else None

    def close(self) -> None:
        self.closed = True
        try:
            self._ws.close()
        except Exception:
            pass
        self._thread.join(timeout=5)


class WsFleet:
    """N idle tabs connected for the duration of a run (they only receive)."""

    def __init__(self, port: int, n: int) -> None:
        self.port, self.n = port, n
        self.clients: list[ViserWsClient] = []

    def start(self) -> None:
        for _ in range(self.n):
            self.clients.append(ViserWsClient(self.port).connect())
        for c in self.clients:
            c.wait_for_gui("Frame")

    def stop(self) -> dict[str, Any]:
        stats = {
            "clients": len(self.clients),
            "frames_received_min": min((c.n_frames_rx for c in self.clients), default=0),
            "errors": [c.error for c in self.clients if c.error],
        }
        for c in self.clients:
            c.close()
        return stats
