"""REST API: FastAPI's TestClient and a real socket on 127.0.0.1, the 409 conflict, id checks,
JSON errors, tokens, export, and two clients editing one demo at once losing nothing."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.server.rest import create_api
from app.server.service import InspectorService


@pytest.fixture
def client(dataset: Path) -> TestClient:
    service = InspectorService(dataset)
    return TestClient(create_api(service), raise_server_exceptions=False)


def test_health_and_openapi(client: TestClient) -> None:
    r = client.get("/api/health")
    assert r.status_code == 200 and r.json()["status"] == "ok"
    spec = client.get("/openapi.json").json()
    for path in (
        "/api/demos",
        "/api/demos/{demo_id}",
        "/api/demos/{demo_id}/skeleton",
        "/api/demos/{demo_id}/revisions",
        "/api/demos/{demo_id}/corrections",
        "/api/export",
        "/api/health",
    ):
        assert path in spec["paths"], path


def test_demo_list_puts_warnings_first(client: TestClient) -> None:
    rows = client.get("/api/demos").json()
    assert [r["id"] for r in rows] == ["demo_001", "demo_000"]
    first = rows[0]
    assert first["warnings"] == ["ambiguous crossing"] and first["min_confidence"] == 0.35
    assert {"id", "rope", "split", "review", "revision", "warnings"} <= set(first)
    assert first["rope"] == "rope_a" and first["split"] == "val" and first["revision"] is None


def test_flip_creates_revision_and_stale_base_is_409(client: TestClient, dataset: Path) -> None:
    sk = client.get("/api/demos/demo_000/skeleton").json()
    assert sk["revision"] is None and len(sk["crossings"]) == 1
    before = sk["crossings"][0]
    body = {"base": None, "author": "alice", "edits": [{"op": "flip", "crossing": 0}]}
    r = client.post("/api/demos/demo_000/corrections", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["revision"] == 1
    # Saved at once, append-only, on disk with author, edits and code version.
    doc = json.loads((dataset / "demos/demo_000/revisions/000001.json").read_text())
    assert doc["author"] == "alice" and doc["edits"] == body["edits"]
    assert doc["code_version"].startswith("ropetwin")
    after = client.get("/api/demos/demo_000/skeleton").json()
    assert after["revision"] == 1
    c = after["crossings"][0]
    assert c["s_over"] == pytest.approx(before["s_under"], abs=1e-9)
    assert c["s_under"] == pytest.approx(before["s_over"], abs=1e-9)
    # The new particles put the (new) over strand on top at the crossing.
    parts = np.asarray(after["particles"])
    n = len(parts) - 1
    z_over = parts[int(round(c["s_over"] * n)), 2]
    z_under = parts[int(round(c["s_under"] * n)), 2]
    assert z_over > z_under + 0.005
    # Someone else still on base None: conflict, nothing written.
    r2 = client.post("/api/demos/demo_000/corrections", json=body)
    assert r2.status_code == 409
    assert r2.json()["error"] == "stale_revision" and "latest" in r2.json()["message"]
    assert sorted(p.name for p in (dataset / "demos/demo_000/revisions").glob("0*.json")) == [
        "000001.json"
    ]
    revs = client.get("/api/demos/demo_000/revisions").json()
    assert [r["number"] for r in revs] == [1] and revs[0]["author"] == "alice"
    # Viewing the old state is still possible: perception is never rewritten.
    assert (dataset / "demos/demo_000/derived/perception.json").exists()


def test_restore_and_review(client: TestClient) -> None:
    flip = {"base": None, "author": "a", "edits": [{"op": "flip", "crossing": 0}]}
    assert client.post("/api/demos/demo_000/corrections", json=flip).status_code == 200
    mv = {"base": 1, "author": "b", "edits": [{"op": "move", "node": 5, "position": [0, 0, 0.01]}]}
    assert client.post("/api/demos/demo_000/corrections", json=mv).status_code == 200
    r = client.post("/api/demos/demo_000/restore", json={"revision": 1, "base": 2, "author": "c"})
    assert r.status_code == 200 and r.json()["revision"] == 3
    s1 = client.get("/api/demos/demo_000/skeleton", params={"revision": 1}).json()
    s3 = client.get("/api/demos/demo_000/skeleton").json()
    assert s3["nodes"] == s1["nodes"] and s3["revision"] == 3
    r = client.post("/api/demos/demo_000/review", json={"state": "reviewed", "by": "c"})
    assert r.status_code == 200
    row = [d for d in client.get("/api/demos").json() if d["id"] == "demo_000"][0]
    assert row["review"] == "reviewed" and row["revision"] == 3
    bad = client.post("/api/demos/demo_000/review", json={"state": "maybe", "by": "c"})
    assert bad.status_code == 400 and "review state" in bad.json()["message"]


@pytest.mark.parametrize(
    "path,status,error",
    [
        ("/api/demos/..%2F..%2Fetc", 404, "http"),  # starlette decodes %2F: no such route
        # httpx (like browsers, RFC 3986) removes a literal ".." segment before sending, so
        # "/api/demos/.." would ask for /api; percent-encoded it reaches the id check (a raw
        # request line with a literal ".." is sent in the real-socket test below)
        ("/api/demos/%2E%2E", 400, "bad_id"),
        ("/api/demos/.hidden", 400, "bad_id"),
        ("/api/demos/a%20b", 400, "bad_id"),
        ("/api/demos/nope", 404, "not_found"),
        ("/api/demos/nope/skeleton", 404, "not_found"),
        ("/api/demos/demo_000/skeleton?revision=7", 404, "not_found"),
    ],
)
def test_ids_are_validated_with_json_errors(
    client: TestClient, path: str, status: int, error: str
) -> None:
    r = client.get(path)
    assert r.status_code == status, r.text
    assert r.json()["error"] == error and r.json()["message"]


def test_bad_edits_are_json_errors_and_server_keeps_serving(client: TestClient) -> None:
    # 409: valid edits that do not fit this skeleton; 422: malformed requests (ERROR_RESPONSES)
    cases = [
        ({"base": None, "edits": [{"op": "flip", "crossing": 9}]}, 409, "bad_edit"),
        ({"base": None, "edits": [{"op": "explode"}]}, 422, "invalid_request"),
        (
            {"base": None, "edits": [{"op": "move", "node": 0, "position": [1, "x", 2]}]},
            422,
            "invalid_request",
        ),
        ({"base": None, "edits": []}, 422, "invalid_request"),
        ({"base": "one", "edits": [{"op": "flip", "crossing": 0}]}, 422, "invalid_request"),
        ({"edits": [{"op": "flip", "crossing": 0}]}, 422, "invalid_request"),
    ]
    for body, status, error in cases:
        r = client.post("/api/demos/demo_000/corrections", json=body)
        assert (r.status_code, r.json()["error"]) == (status, error), (body, r.text)
        assert r.json()["message"]
    for ctype in ("x", "application/json"):
        r = client.post(
            "/api/demos/demo_000/corrections", content=b"{not json", headers={"content-type": ctype}
        )
        assert r.status_code == 422 and r.json()["error"] == "invalid_request", r.text
    assert client.get("/api/health").status_code == 200
    assert client.get("/api/demos/demo_000/revisions").json() == []


def test_token_guards_writes(dataset: Path) -> None:
    api = TestClient(create_api(InspectorService(dataset), token="s3cret"))
    body = {"base": None, "author": "t", "edits": [{"op": "flip", "crossing": 0}]}
    r = api.post("/api/demos/demo_000/corrections", json=body)
    assert r.status_code == 401 and r.json()["error"] == "unauthorized"
    assert api.get("/api/demos").status_code == 200  # reads stay open
    r = api.post(
        "/api/demos/demo_000/corrections", json=body, headers={"Authorization": "Bearer s3cret"}
    )
    assert r.status_code == 200


def test_export_uses_latest_revision_and_loads_back(client: TestClient, tmp_path: Path) -> None:
    flip = {"base": None, "author": "a", "edits": [{"op": "flip", "crossing": 0}]}
    assert client.post("/api/demos/demo_000/corrections", json=flip).status_code == 200
    out = tmp_path / "exp"
    r = client.post("/api/export", json={"format": "npz", "out": str(out), "splits": ["train"]})
    assert r.status_code == 200, r.text
    assert r.json()["n_episodes"] == 1
    files = sorted(out.rglob("*.npz"))
    assert files, list(out.rglob("*"))
    r = client.post("/api/export", json={"format": "zip", "out": str(tmp_path / "x")})
    assert r.status_code == 400 and "zip" in r.json()["message"], r.text
    r = client.post("/api/export", json={"format": "npz", "out": str(out)})  # exists
    assert r.status_code == 409 and r.json()["error"] == "export_exists", r.text
    r = client.post(
        "/api/export", json={"format": "npz", "out": str(tmp_path / "y"), "splits": ["x"]}
    )
    assert r.status_code == 404 and r.json()["error"] == "not_found", r.text


def _raw_get(base_url: str, target: str) -> tuple[int, dict]:
    """GET with the request line exactly as given (no client normalises its path)."""
    import socket

    url = httpx.URL(base_url)
    with socket.create_connection((url.host, url.port), timeout=30) as sock:
        sock.sendall(f"GET {target} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".encode())
        data = b""
        while chunk := sock.recv(65536):
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    return int(head.split()[1]), json.loads(body)


def test_real_socket_conflict_and_concurrent_editors_lose_nothing(running) -> None:
    base_url = running.api_url
    assert base_url.startswith("http://127.0.0.1:")
    status, body = _raw_get(base_url, "/api/demos/..")  # a literal "..": the id check's 400
    assert (status, body["error"]) == (400, "bad_id"), body
    with httpx.Client(base_url=base_url, timeout=30) as h:
        assert h.get("/api/health").json()["status"] == "ok"
        body = {"base": None, "author": "x", "edits": [{"op": "flip", "crossing": 0}]}
        assert h.post("/api/demos/demo_001/corrections", json=body).status_code == 200
        r = h.post("/api/demos/demo_001/corrections", json=body)
        assert r.status_code == 409 and r.json()["error"] == "stale_revision"

    # Two editors hammer one demo; each retries on 409 from the new latest. Every accepted
    # edit must be in the history, in one linear chain, with nothing overwritten.
    per_editor = 4
    accepted: dict[str, list[int]] = {"ann": [], "bob": []}
    conflicts = {"ann": 0, "bob": 0}

    def editor(name: str, node: int) -> None:
        with httpx.Client(base_url=base_url, timeout=60) as h:
            done = 0
            while done < per_editor:
                latest = h.get("/api/demos/demo_000").json()["revision"]
                pos = [0.01 * done, 0.02 * node, 0.005]
                edit = {"op": "move", "node": node, "position": pos}
                r = h.post(
                    "/api/demos/demo_000/corrections",
                    json={"base": latest, "author": name, "edits": [edit]},
                )
                if r.status_code == 409:
                    conflicts[name] += 1
                    continue
                assert r.status_code == 200, r.text
                accepted[name].append(r.json()["revision"])
                done += 1

    threads = [
        threading.Thread(target=editor, args=("ann", 3)),
        threading.Thread(target=editor, args=("bob", 7)),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    with httpx.Client(base_url=base_url, timeout=30) as h:
        revs = h.get("/api/demos/demo_000/revisions").json()
        final = h.get("/api/demos/demo_000/skeleton").json()
    assert len(revs) == 2 * per_editor
    assert [r["number"] for r in revs] == list(range(1, 2 * per_editor + 1))
    assert all(r["base"] == (None if r["number"] == 1 else r["number"] - 1) for r in revs)
    by_author = {n: [r["number"] for r in revs if r["author"] == n] for n in accepted}
    assert by_author == {n: sorted(v) for n, v in accepted.items()}
    # Both editors' last moves survive in the final skeleton (each built on the other's).
    assert final["nodes"][3] == pytest.approx([0.01 * (per_editor - 1), 0.06, 0.005])
    assert final["nodes"][7] == pytest.approx([0.01 * (per_editor - 1), 0.14, 0.005])


def test_oversized_bodies_are_refused_and_the_server_keeps_serving(client: TestClient) -> None:
    from app.server.rest import MAX_BODY_BYTES

    big = b'{"base": null, "author": "' + b"x" * (MAX_BODY_BYTES + 10) + b'", "edits": []}'
    declared = client.post(
        "/api/demos/demo_000/corrections",
        content=big,
        headers={"content-type": "application/json"},
    )
    assert declared.status_code == 413 and declared.json()["error"] == "too_large"

    def chunks():  # no Content-Length: counted while streaming
        for i in range(0, len(big), 1 << 20):
            yield big[i : i + (1 << 20)]

    streamed = client.post(
        "/api/demos/demo_000/corrections",
        content=chunks(),
        headers={"content-type": "application/json"},
    )
    assert streamed.status_code == 413 and "limit" in streamed.json()["message"]
    assert client.get("/api/health").json()["status"] == "ok"
    assert client.get("/api/demos/demo_000/revisions").json() == []  # nothing was saved
