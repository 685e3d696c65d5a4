"""One path policy for exports (issue 14 item 6): the Export panel's job and REST both go
through `InspectorService.export_target`; errors name what to do, not developer flags."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.server.rest import create_api
from app.server.service import BadExportPathError, ExportExistsError, InspectorService


@pytest.fixture
def service(dataset: Path) -> InspectorService:
    return InspectorService(dataset, export_root=dataset.parent / "exports")


def test_targets_stay_inside_the_export_root(service: InspectorService, tmp_path: Path) -> None:
    root = (tmp_path / "exports").resolve()
    assert service.export_target("a-npz") == root / "a-npz"
    assert service.export_target(str(root / "b")) == root / "b"  # absolute, but inside
    for bad in ("../out", str(tmp_path / "elsewhere"), ".", "", "a/../../x"):
        with pytest.raises(BadExportPathError, match="export root|name the folder"):
            service.export_target(bad)


def test_panel_job_and_rest_refuse_alike(service: InspectorService, tmp_path: Path) -> None:
    outside = str(tmp_path / "elsewhere")
    with pytest.raises(BadExportPathError) as job_err:
        service.export_job("npz", outside)
    client = TestClient(create_api(service), raise_server_exceptions=False)
    r = client.post("/api/export", json={"format": "npz", "out": outside})
    assert (r.status_code, r.json()["error"]) == (400, "bad_path")
    assert r.json()["message"] == str(job_err.value)
    assert not (tmp_path / "elsewhere").exists()


def test_existing_folder_needs_overwrite_and_the_message_says_how(
    service: InspectorService,
) -> None:
    first = service.export("npz", "same")
    assert first["n_episodes"] == 2
    with pytest.raises(ExportExistsError) as err:
        service.export_job("npz", "same")
    msg = str(err.value)
    assert "already exists" in msg and '"Overwrite"' in msg
    assert "overwrite=True" not in msg and "--overwrite" not in msg and ".tmp" not in msg
    client = TestClient(create_api(service), raise_server_exceptions=False)
    r = client.post("/api/export", json={"format": "npz", "out": "same"})
    assert (r.status_code, r.json()["error"]) == (409, "export_exists")
    r = client.post("/api/export", json={"format": "npz", "out": "same", "overwrite": True})
    assert r.status_code == 200, r.text
    job = service.export_job("npz", "same", overwrite=True)
    assert job.wait(120) and job.state == "done", job.error
    assert Path(job.result["out"]) == service.export_target("same")


def test_a_write_error_names_the_export_not_its_temp_folder(
    service: InspectorService, monkeypatch
) -> None:
    import errno

    import core.export.exporter as exporter

    def full(*_a, **_k):
        tmp = service.export_target("x").parent / ".x.tmp-1234"
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp))

    monkeypatch.setattr(exporter, "export_dataset", full)
    with pytest.raises(OSError) as err:
        service.export("npz", "x")
    assert err.value.filename == str(service.export_target("x"))
    assert ".tmp" not in str(err.value) and "No space left" in str(err.value)
