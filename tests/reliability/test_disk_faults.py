"""Disk full and read-only dataset folders under the real server: a clear error over REST
(507/503 JSON) and in the UI (a notification), the edit is kept so it can be retried, nothing
already saved is damaged, and the retry succeeds once the disk is fixed.

Root ignores permission bits, so `chmod` proves nothing here: the dataset lives on a tiny
tmpfs mount that is filled up (ENOSPC) or remounted read-only (EROFS). Without the right to
mount, those tests skip; the "file where a folder is expected" test needs no privileges.
"""

from __future__ import annotations

import contextlib
import errno
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from reliability_helpers import check_dataset, move_edit, start_server
from reliability_ws import ViserWsClient


@contextlib.contextmanager
def tmpfs(path: Path, size_kb: int) -> Iterator[Path]:
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(path)],
        capture_output=True,
        text=True,
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()})")
    try:
        yield path
    finally:
        for _ in range(20):
            if subprocess.run(["umount", str(path)], capture_output=True).returncode == 0:
                break
            time.sleep(0.25)


def fill(disk: Path) -> Path:
    """Write a filler file until the file system is full."""
    filler = disk / "filler.bin"
    with open(filler, "wb") as fh:
        chunk = b"\0" * 65536
        try:
            while True:
                fh.write(chunk)
                fh.flush()
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
    # tmpfs can still hand out a few bytes: take them too
    with contextlib.suppress(OSError), open(disk / "filler2.bin", "wb") as fh:
        while True:
            fh.write(b"\0" * 512)
            fh.flush()
    return filler


def _snapshot_files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and "revisions" in p.parts and not p.name.startswith(".")
    }


def _post(server, demo: str, base, edit) -> httpx.Response:
    return httpx.post(
        f"{server.api_url}/api/demos/{demo}/corrections",
        json={"base": base, "author": "disk", "edits": [edit]},
        timeout=60,
    )


def _first_crossing(tab: ViserWsClient, timeout: float = 120.0) -> str:
    """The first crossing the Fix panel lists, once the tab's demo has loaded."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        options = tab.prop("Crossing", "options") or []
        hit = next((str(o) for o in options if str(o).startswith("C")), None)
        if hit:
            return hit
        time.sleep(0.1)
    raise TimeoutError(f"the Fix panel listed no crossing (options {options})")


def _ui_flip_and_apply(tab: ViserWsClient) -> None:
    first = _first_crossing(tab)
    tab.set_slider("Crossing", first)  # a dropdown takes its value like a slider
    time.sleep(0.3)
    tab.click("Flip over/under")
    time.sleep(0.3)
    tab.click("Apply")


@pytest.mark.parametrize("fault", ["full", "readonly"])
def test_disk_fault_gives_clear_error_and_keeps_edit(
    dataset: Path, tmp_path: Path, fault: str
) -> None:
    with tmpfs(tmp_path / "disk", 1024) as disk:
        ds = disk / "ds"
        shutil.copytree(dataset, ds)
        server = start_server(ds)
        tab = None
        try:
            # the tab opens the first listed demo; REST edits the other one
            ui_demo = httpx.get(f"{server.api_url}/api/demos", timeout=30).json()[0]["id"]
            rest_demo = "demo_001" if ui_demo == "demo_000" else "demo_000"
            r = _post(server, rest_demo, None, move_edit(3, 1))
            assert r.status_code == 200, r.text
            tab = ViserWsClient(server.viser_port).connect()
            tab.wait_for_gui("Apply")
            _first_crossing(tab)
            time.sleep(1.0)
            saved = _snapshot_files(ds)
            if fault == "full":
                filler = fill(disk)
                want_status, want_text = 507, "No space left"
            else:
                subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
                want_status, want_text = 503, "Read-only"
            # REST: a clear JSON error, nothing saved, the server keeps serving
            edit = move_edit(5, 2)
            r = _post(server, rest_demo, 1, edit)
            assert r.status_code == want_status, r.text
            body = r.json()
            assert want_text in body["message"] and "retry" in body["message"], body
            assert httpx.get(f"{server.api_url}/api/health", timeout=30).status_code == 200
            revs = httpx.get(f"{server.api_url}/api/demos/{rest_demo}/revisions", timeout=30)
            assert revs.status_code == 200 and len(revs.json()) == 1
            r = httpx.post(
                f"{server.api_url}/api/export",
                json={"format": "npz", "out": "exp"},  # inside the export root, on the disk
                timeout=60,
            )
            assert r.status_code == want_status and want_text in r.json()["message"], r.text
            assert not (disk / "exports" / "exp").exists()
            # UI: the tab (showing demo_001, the first listed) flips a crossing and applies
            _ui_flip_and_apply(tab)
            title, text = tab.wait_notification(want_text)
            assert "Error" in title, (title, text)
            # nothing already saved changed, no half file, no temp file left behind
            assert _snapshot_files(ds) == saved
            report = check_dataset(ds)
            assert report["problems"] == [] and report["temp_files"] == []
            # fix the disk: the same REST request and the UI's kept edit both go through
            if fault == "full":
                filler.unlink()
                (disk / "filler2.bin").unlink(missing_ok=True)
            else:
                subprocess.run(["mount", "-o", "remount,rw", str(disk)], check=True)
            r = _post(server, rest_demo, 1, edit)
            assert r.status_code == 200 and r.json()["revision"] == 2, r.text
            tab.click("Apply")
            tab.wait_notification("Saved")
            revs = httpx.get(f"{server.api_url}/api/demos/{ui_demo}/revisions", timeout=30)
            assert [e["op"] for e in revs.json()[-1]["edits"]] == ["flip"]
        finally:
            if tab is not None:
                tab.close()
            server.stop()
            subprocess.run(["mount", "-o", "remount,rw", str(disk)], capture_output=True)


def test_file_where_a_folder_is_expected(dataset: Path) -> None:
    """No privileges needed: revisions/ is a file, so nothing can be saved for that demo."""
    (dataset / "demos/demo_000/revisions").write_text("not a folder")
    server = start_server(dataset)
    try:
        r = _post(server, "demo_000", None, move_edit(3, 1))
        # a file in the way of a folder: 503 storage_error (ERROR_RESPONSES), not a 500
        assert r.status_code == 503 and r.json()["error"] == "storage_error", r.text
        assert "revisions" in r.json()["message"], r.json()
        r = _post(server, "demo_001", None, move_edit(3, 1))  # other demos are unaffected
        assert r.status_code == 200, r.text
        assert httpx.get(f"{server.api_url}/api/health", timeout=30).status_code == 200
    finally:
        server.stop()
    assert (dataset / "demos/demo_000/revisions").read_text() == "not a folder"
