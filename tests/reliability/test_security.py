"""Security: loopback by default, tokens on every write (both ways), no way out of the dataset
or the export root, and nothing from the dataset is ever executed."""

from __future__ import annotations

import os
import pickle
import re
import socket
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from reliability_helpers import REPO, move_edit, start_server

from app.server.rest import create_api
from app.server.service import BadRequestError, InspectorService, NotFoundError

WRITE_METHODS = {"post", "put", "patch", "delete"}


def _non_loopback_ip() -> str | None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.255.255.255", 1))  # no packet is sent for UDP connect
            ip = s.getsockname()[0]
        except OSError:
            return None
    return None if ip.startswith("127.") else ip


def _write_routes(spec: dict) -> list[tuple[str, str]]:
    return [(m, p) for p, ops in spec["paths"].items() for m in ops if m.lower() in WRITE_METHODS]


def _body_for(path: str) -> dict:
    if path.endswith("/corrections"):
        return {"base": None, "edits": [move_edit(2, 1)]}
    if path.endswith("/restore"):
        return {"revision": 1, "base": None}
    if path.endswith("/review"):
        return {"state": "reviewed"}
    if path.endswith("/export"):
        return {"format": "npz", "out": "tok-export"}
    return {}


def _call(client, method: str, path: str, headers: dict) -> httpx.Response:
    url = path.replace("{demo_id}", "demo_000")
    return client.request(method.upper(), url, json=_body_for(path), headers=headers)


def test_default_bind_is_loopback_only(dataset: Path) -> None:
    server = start_server(dataset)  # no --host: the default
    try:
        assert server.api_url.startswith("http://127.0.0.1:")
        assert server.viser_url.startswith("http://127.0.0.1:")
        assert server.token is None
        ip = _non_loopback_ip()
        if ip is not None:  # the same ports must not answer on the machine's other address
            for url in (server.api_url, server.viser_url):
                port = int(url.rsplit(":", 1)[1])
                with pytest.raises(OSError), socket.create_connection((ip, port), timeout=2):
                    pass
    finally:
        server.stop()


def test_non_loopback_bind_refuses_to_start_without_token(dataset: Path) -> None:
    with pytest.raises(RuntimeError, match="without a write token"):
        start_server(dataset, host="0.0.0.0", timeout=60)  # no --token given


def test_non_loopback_bind_never_serves_writes_without_token(dataset: Path) -> None:
    server = start_server(dataset, host="0.0.0.0", token="generate")
    try:
        assert server.token and server.token != "generate", "the generated token is printed"
        assert len(server.token) >= 16
        api = server.api_url
        body = {"base": None, "edits": [move_edit(2, 1)]}
        url = f"{api}/api/demos/demo_000/corrections"
        r = httpx.post(url, json=body, timeout=30)
        assert r.status_code == 401 and r.json()["error"] == "unauthorized"
        r = httpx.post(url, json=body, headers={"Authorization": "Bearer wrong"}, timeout=30)
        assert r.status_code == 401
        assert not (dataset / "demos/demo_000/revisions").exists() or not list(
            (dataset / "demos/demo_000/revisions").glob("0*.json")
        )
        assert httpx.get(f"{api}/api/demos", timeout=30).status_code == 200  # reads stay open
        r = httpx.post(url, json=body, headers=server.headers(), timeout=30)
        assert r.status_code == 200, r.text
        r = httpx.post(url, json={**body, "base": 1}, headers={"X-Token": server.token}, timeout=30)
        assert r.status_code == 200, r.text
    finally:
        server.stop()


def test_every_write_route_needs_the_token_when_set(dataset: Path, tmp_path: Path) -> None:
    service = InspectorService(dataset)
    api = create_api(service, token="s3cret-token", export_root=tmp_path / "exports")
    client = TestClient(api, raise_server_exceptions=False)
    routes = _write_routes(client.get("/openapi.json").json())
    assert len(routes) >= 4, routes  # corrections, restore, review, export at least
    for method, path in routes:
        for headers in ({}, {"Authorization": "Bearer nope"}, {"X-Token": ""}):
            r = _call(client, method, path, headers)
            assert r.status_code == 401, (method, path, headers, r.status_code, r.text)
            assert r.json()["error"] == "unauthorized"
    assert not (dataset / "demos/demo_000/revisions").exists()
    assert not (tmp_path / "exports" / "tok-export").exists()
    # ... and with the token every write goes through (in an order where each is valid).
    good = {"Authorization": "Bearer s3cret-token"}
    order = sorted(routes, key=lambda mp: ("corrections" not in mp[1], mp[1]))
    for method, path in order:
        r = _call(client, method, path, good)
        assert r.status_code != 401, (method, path, r.text)
        assert r.status_code < 500, (method, path, r.text)


def test_writes_open_without_token_on_loopback(dataset: Path) -> None:
    client = TestClient(create_api(InspectorService(dataset)), raise_server_exceptions=False)
    r = client.post(
        "/api/demos/demo_000/corrections", json={"base": None, "edits": [move_edit(1, 2)]}
    )
    assert r.status_code == 200, r.text


# (id as sent, answer): 400 from the id check, 404 where the path matches no route (the client
# drops a literal "..", starlette decodes %2F into a separator, or a double-encoded name)
BAD_IDS = [
    ("..", 404),
    ("...", 400),
    ("%2e%2e", 400),
    ("..%2F..%2Fdataset.json", 404),
    ("%2E%2E%2F%2E%2E%2Fdataset.json", 404),
    ("..%5C..%5Cdataset.json", 400),
    ("%2Fetc%2Fpasswd", 404),
    ("%252e%252e%252fdataset.json", 404),
    ("demo_000%00", 400),
    (".hidden", 400),
    ("-rf", 400),
    ("a" * 200, 400),
]


@pytest.mark.parametrize("bad,status", BAD_IDS)
def test_demo_ids_cannot_escape(dataset: Path, bad: str, status: int) -> None:
    client = TestClient(create_api(InspectorService(dataset)), raise_server_exceptions=False)
    error = "bad_id" if status == 400 else "http"
    for suffix in ("", "/skeleton", "/revisions"):
        r = client.get(f"/api/demos/{bad}{suffix}")
        assert (r.status_code, r.json()["error"]) == (status, error), (bad, suffix, r.text)
        assert r.json()["message"]
    r = client.post(
        f"/api/demos/{bad}/corrections", json={"base": None, "edits": [move_edit(1, 1)]}
    )
    assert (r.status_code, r.json()["error"]) == (status, error), (bad, r.text)
    # Nothing was written anywhere but the demos that exist.
    written = [p for p in dataset.parent.rglob("revisions") if p.is_dir()]
    assert written == []


def test_symlinked_demo_is_refused(dataset: Path, tmp_path: Path) -> None:
    outside = tmp_path / "outside"
    (outside / "derived").mkdir(parents=True)
    src = dataset / "demos" / "demo_000"
    for name in ("meta.json", "teleop.npz"):
        (outside / name).write_bytes((src / name).read_bytes())
    (outside / "derived/perception.json").write_bytes(
        (src / "derived/perception.json").read_bytes()
    )
    os.symlink(outside, dataset / "demos" / "evil")
    # revisions/ inside a real demo leading out is refused too
    os.symlink(tmp_path / "elsewhere", dataset / "demos" / "demo_001" / "revisions")
    client = TestClient(create_api(InspectorService(dataset)), raise_server_exceptions=False)
    for demo in ("evil", "demo_001"):
        r = client.post(
            f"/api/demos/{demo}/corrections", json={"base": None, "edits": [move_edit(1, 1)]}
        )
        assert r.status_code == 422, r.text
        assert "outside the dataset" in r.json()["message"]
    assert not (outside / "revisions").exists()
    assert not (tmp_path / "elsewhere").exists()


def test_export_paths_stay_inside_export_root(dataset: Path, tmp_path: Path) -> None:
    root = tmp_path / "exports"
    root.mkdir()
    victim = tmp_path / "victim"
    os.symlink(victim, root / "link")
    client = TestClient(
        create_api(InspectorService(dataset), export_root=root), raise_server_exceptions=False
    )
    bad = [
        "../escaped",
        "a/../../escaped",
        str(tmp_path / "absolute"),
        "/tmp/ropetwin-absolute-escape",
        "link",
        "link/sub",
        ".",
        "",
        "\x00x",
    ]
    for out in bad:
        r = client.post("/api/export", json={"format": "npz", "out": out})
        # an empty name or a NUL byte fails the request schema (422); the rest resolve
        # outside the root (400)
        want = (422, "invalid_request") if out in ("", "\x00x") else (400, "bad_path")
        assert (r.status_code, r.json()["error"]) == want, (out, r.text)
        assert r.json()["message"]
    assert not (tmp_path / "escaped").exists() and not (tmp_path / "absolute").exists()
    assert not victim.exists() and not Path("/tmp/ropetwin-absolute-escape").exists()
    # An encoded separator is just a character of a folder name inside the root.
    client.post("/api/demos/demo_000/corrections", json={"base": None, "edits": [move_edit(1, 1)]})
    r = client.post("/api/export", json={"format": "npz", "out": "..%2Fenc"})
    assert r.status_code == 200 and (root / "..%2Fenc").is_dir(), r.text
    for p in tmp_path.iterdir():
        assert p.name in ("exports", "ds", "victim") or not p.name.startswith("enc"), p
    # Exporting the same folder twice is a clear 409, not a crash.
    r1 = client.post("/api/export", json={"format": "npz", "out": "same"})
    r2 = client.post("/api/export", json={"format": "npz", "out": "same"})
    assert r2.status_code == 409 and "exists" in r2.json()["message"], (r1.text, r2.text)


class _Boom:
    """Unpickling this would create a marker file: proof that code from data ran."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def test_checkpoints_from_the_dataset_never_run_code(dataset: Path, tmp_path: Path) -> None:
    marker = tmp_path / "PWNED"
    run = dataset / "runs" / "evil"
    run.mkdir(parents=True)
    payload = pickle.dumps(_Boom(str(marker)))
    (run / "model.safetensors").write_bytes(payload)
    (run / "model.pt").write_bytes(payload)
    (run / "config.json").write_text('{"variant": "particles"}')
    from core.policy.checkpoint import CheckpointMismatchError

    service = InspectorService(dataset)
    with pytest.raises(CheckpointMismatchError) as info:
        service.load_run("evil")
    assert "safetensors" in str(info.value) or "model.safetensors" in str(info.value)
    assert not marker.exists()
    for name in ("../evil", "/etc", "evil/../../x"):
        with pytest.raises((BadRequestError, NotFoundError)):
            service.load_run(name)


UNSAFE = [
    (re.compile(r"\bpickle\.loads?\("), "pickle.load"),
    (re.compile(r"allow_pickle\s*=\s*True"), "np.load(allow_pickle=True)"),
    (re.compile(r"(?<![.\w])(?:eval|exec)\("), "eval/exec"),
    (re.compile(r"yaml\.load\((?![^)]*SafeLoader)"), "yaml.load without SafeLoader"),
    (re.compile(r"shell\s*=\s*True"), "subprocess shell=True"),
]


def test_no_code_path_deserialises_executable_data() -> None:
    found = []
    for folder in ("core", "app"):
        for py in sorted((REPO / folder).rglob("*.py")):
            text = py.read_text(encoding="utf-8")
            for i, line in enumerate(text.splitlines(), 1):
                if line.lstrip().startswith("#"):
                    continue
                for pattern, what in UNSAFE:
                    if pattern.search(line):
                        found.append(f"{py.relative_to(REPO)}:{i}: {what}")
                if "torch.load(" in line and "weights_only=True" not in line:
                    found.append(f"{py.relative_to(REPO)}:{i}: torch.load without weights_only")
    assert found == [], "\n".join(found)


def test_viser_session_needs_the_token_when_set(dataset: Path) -> None:
    """A tab on a token-protected server cannot save until the token is typed in, both ways."""
    import time

    from reliability_ws import ViserWsClient

    server = start_server(dataset, token="ui-token-0123456789")
    tab = None

    def saved() -> list[Path]:
        return sorted((dataset / "demos").glob("*/revisions/0*.json"))

    try:
        tab = ViserWsClient(server.viser_port).connect()
        tab.wait_for_gui("Apply")
        tab.wait_for_gui("Write token")
        first = tab.wait_until(
            lambda: next(
                (o for o in tab.prop("Crossing", "options") or () if str(o).startswith("C")), None
            ),
            "the demo's crossings listed",
        )
        tab.set_slider("Crossing", first)
        time.sleep(0.3)
        tab.click("Flip over/under")
        time.sleep(0.3)
        tab.click("Apply")
        tab.wait_notification("token")
        time.sleep(1.0)
        assert saved() == [], "a tab without the token saved a revision"
        tab.send_update(tab.wait_for_gui("Write token"), value="wrong-token")
        tab.wait_notification("Wrong token")
        tab.click("Apply")
        time.sleep(2.0)
        assert saved() == []
        tab.send_update(tab.wait_for_gui("Write token"), value="ui-token-0123456789")
        tab.wait_notification("Unlocked")
        tab.click("Apply")  # the pending edit was kept all along
        tab.wait_notification("Saved")
        assert len(saved()) == 1
    finally:
        if tab is not None:
            tab.close()
        server.stop()
