"""The bad-input corpus (tests/data/bad, made by make_bad_corpus.py): every case gives its clear
error naming the file and the reason, from the loaders, from the CLI and over REST (4xx JSON),
and the server keeps serving afterwards."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from make_bad_corpus import CASES, generate
from typer.testing import CliRunner

from app.cli import app as cli_app
from app.server.rest import create_api
from app.server.service import InspectorService


@pytest.fixture(scope="session")
def corpus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh copy of the corpus (regenerated, so the generator itself is tested too)."""
    out = tmp_path_factory.mktemp("bad")
    generate(out)
    return out


def _expected(corpus: Path, name: str) -> dict:
    return json.loads((corpus / name / "expected.json").read_text())


def _load(kind: str, d: Path, exp: dict):
    """Read a case with the library loader its kind names (decode everything)."""
    if kind == "snapshot":
        from core.data.snapshot import read_snapshot

        snap = read_snapshot(d / exp["input"])
        for cam in snap.camera_names:
            snap.rgb(cam), snap.depth(cam), snap.mask(cam)
        return snap
    if kind == "perception":
        from core.perception import perceive

        return perceive(d / exp["input"])
    if kind == "teleop":
        from core.data.teleop import import_teleop

        return import_teleop(d / exp["input"])
    if kind == "dataset":
        from core.data.store import Dataset
        from core.perception.derived import initial_particles, read_perception

        ds = Dataset.open(d / exp["input"])
        for info in ds.list_demos():
            demo = ds.demo(info.id)
            demo.revisions().list()
            read_perception(demo)
            initial_particles(demo)
        return ds
    if kind == "checkpoint":
        from core.policy.run import load_policy

        return load_policy(d / exp["input"])
    raise AssertionError(kind)


def _error_names(exc: BaseException) -> set[str]:
    return {c.__name__ for c in type(exc).__mro__}


VOLATILE_KEYS = {"created", "time", "code_version"}  # stamps of when and by which commit


def _without_stamps(doc):
    if isinstance(doc, dict):
        return {k: _without_stamps(v) for k, v in doc.items() if k not in VOLATILE_KEYS}
    if isinstance(doc, list):
        return [_without_stamps(v) for v in doc]
    return doc


def _same_content(a: Path, b: Path) -> bool:
    """Equal bytes, or equal content where a writer stamps the time (JSON), the zip entries'
    dates (NPZ) or random initial weights (a checkpoint's tensors: names, dtypes, shapes and
    metadata must agree, the values of an untrained policy need not)."""
    if a.read_bytes() == b.read_bytes():
        return True
    if a.suffix == ".json":
        try:
            return _without_stamps(json.loads(a.read_text())) == _without_stamps(
                json.loads(b.read_text())
            )
        except ValueError:
            return False  # a broken JSON case must match byte for byte
    if a.suffix == ".npz":
        import numpy as np

        with np.load(a) as za, np.load(b) as zb:
            return sorted(za.files) == sorted(zb.files) and all(
                np.array_equal(za[k], zb[k]) for k in za.files
            )
    if a.suffix == ".safetensors":
        from safetensors import safe_open

        def header(p: Path):
            with safe_open(str(p), framework="pt") as f:
                keys = sorted(f.keys())
                return f.metadata(), [
                    (k, f.get_slice(k).get_dtype(), f.get_slice(k).get_shape()) for k in keys
                ]

        return header(a) == header(b)
    return False


def _tree(root: Path) -> dict[str, Path]:
    return {str(p.relative_to(root)): p for p in sorted(root.rglob("*"))}


def test_corpus_in_repo_is_current(corpus: Path) -> None:
    """The committed corpus is what the generator writes today: the same files and folders,
    each with the same content (regenerate with make_bad_corpus.py after changing a case)."""
    repo_corpus = Path(__file__).resolve().parents[1] / "data" / "bad"
    fresh, committed = _tree(corpus), _tree(repo_corpus)
    hint = "run tests/reliability/make_bad_corpus.py and commit tests/data/bad"
    assert sorted(fresh) == sorted(committed), (
        f"missing {sorted(set(fresh) - set(committed))[:5]}, "
        f"extra {sorted(set(committed) - set(fresh))[:5]}: {hint}"
    )
    differ = [
        rel for rel, p in fresh.items() if p.is_file() and not _same_content(p, committed[rel])
    ]
    assert not differ, f"{differ[:5]} differ: {hint}"


@pytest.mark.parametrize("name", sorted(CASES))
def test_every_case_names_a_specific_reason(corpus: Path, name: str) -> None:
    """A case's reason (or warning) is a specific phrase the message must contain; an empty
    or blank one would match any message."""
    exp = _expected(corpus, name)
    if exp["error"] is not None:
        assert isinstance(exp["reason"], str) and len(exp["reason"].strip()) >= 3, exp
        assert exp["file"], exp
    elif "warning" in exp:
        assert isinstance(exp["warning"], str) and len(exp["warning"].strip()) >= 3, exp
    else:
        assert exp.get("demos"), exp  # a no-error case says what must still load


@pytest.mark.parametrize("name", sorted(CASES))
def test_loader_gives_clear_error(corpus: Path, name: str) -> None:
    exp = _expected(corpus, name)
    d = corpus / name
    if exp["error"] is None:
        result = _load(exp["kind"], d, exp)
        if "warning" in exp:
            assert any(exp["warning"] in w for w in result.diagnostics.warnings), result
        if "demos" in exp:
            assert [i.id for i in result.list_demos()] == exp["demos"]
            for demo_id, revs in exp.get("revisions", {}).items():
                assert result.demo(demo_id).revisions().numbers() == revs
        return
    with pytest.raises(Exception) as info:
        _load(exp["kind"], d, exp)
    exc = info.value
    assert exp["error"] in _error_names(exc), f"{type(exc).__name__}: {exc}"
    msg = str(exc)
    assert str(d / exp["file"]) in msg, f"message does not name {exp['file']}: {msg}"
    assert exp["reason"] in msg, msg


def _cli_args(exp: dict, d: Path, tmp: Path) -> list[list[str]] | None:
    kind, name = exp["kind"], exp["case"]
    new_ds = ["-d", str(tmp / "cli_ds"), "--demo", "x", "--rope", "rope_a"]
    if kind == "snapshot":
        return [["import-snapshot", str(d / exp["input"]), *new_ds]]
    if kind == "teleop":
        return [["import-teleop", str(d / exp["input"]), *new_ds]]
    if kind == "perception" and exp["error"]:
        return [
            ["import-snapshot", str(d / exp["input"]), *new_ds],
            ["process", str(tmp / "cli_ds")],
        ]
    if kind == "checkpoint":
        return [["eval", str(d / exp["input"]), str(tmp / "nope"), "--no-timing"]]
    if kind == "dataset":
        ds = str(d / exp["input"])
        if name.startswith("revision"):
            return [["process", ds, "--demo", "demo_000"]]
        if name.startswith("perception"):
            return [["record", "demo_001", "--dataset", ds, "--out", str(tmp / "x.rrd")]]
        return [["demos", ds]]
    return None


@pytest.mark.parametrize("name", sorted(CASES))
def test_cli_gives_clear_error(corpus: Path, name: str, tmp_path: Path) -> None:
    exp = _expected(corpus, name)
    tmp = tmp_path
    d = tmp_path / name
    shutil.copytree(corpus / name, d)
    steps = _cli_args(exp, d, tmp_path)
    if steps is None:
        pytest.skip("no CLI command reads this input on its own (checked through the API)")
    runner = CliRunner()
    for args in steps[:-1]:
        r = runner.invoke(cli_app, args)
        assert r.exit_code == 0, r.output
    r = runner.invoke(cli_app, steps[-1])
    out = r.output + (r.stderr if r.stderr_bytes is not None else "")
    if exp["error"] is None:
        assert r.exit_code == 0, out
        for demo_id in exp.get("demos", []):
            assert demo_id in out
        assert "not a demo" not in out and "no_meta" not in out
        return
    assert r.exit_code not in (0, None), out
    assert isinstance(r.exception, SystemExit), f"traceback instead of a message: {r.exception!r}"
    assert exp["reason"] in out, out
    # (perception runs on the imported copy, so its error names that folder)
    named = tmp / "cli_ds/demos/x/snapshot" if exp["kind"] == "perception" else d / exp["file"]
    assert str(named) in out, f"does not name {named}: {out}"


def _sweep(client: TestClient, demo_ids: list[str]) -> list[tuple[str, int, dict]]:
    """Every read route + one correction per demo; returns (route, status, json)."""
    seen = []
    for route in ("/api/health", "/api/demos"):
        r = client.get(route)
        seen.append((route, r.status_code, r.json()))
    for demo_id in demo_ids:
        for sub in ("", "/skeleton", "/revisions"):
            route = f"/api/demos/{demo_id}{sub}"
            r = client.get(route)
            seen.append((route, r.status_code, r.json()))
        body = {"base": None, "edits": [{"op": "flip", "crossing": 0}]}
        route = f"/api/demos/{demo_id}/corrections"
        r = client.post(route, json=body)
        seen.append((route, r.status_code, r.json()))
    return seen


DATASET_CASES = sorted(n for n in CASES if n.startswith(("demo_", "revision", "perception_")))


@pytest.mark.parametrize("name", DATASET_CASES)
def test_rest_gives_4xx_json_and_keeps_serving(corpus: Path, name: str, tmp_path: Path) -> None:
    exp = _expected(corpus, name)
    ds = tmp_path / "dataset"
    shutil.copytree(corpus / name / "dataset", ds)
    client = TestClient(create_api(InspectorService(ds)), raise_server_exceptions=False)
    seen = _sweep(client, ["demo_000", "demo_001"])
    for route, status, body in seen:
        assert status < 500, (route, status, body)
        if status >= 400:
            assert body.get("message"), (route, body)
    if exp["error"] is not None:
        errors = [(r, s, b) for r, s, b in seen if s == 422]
        assert errors, f"no route reported {exp['file']}: {seen}"
        want = str(ds / Path(exp["file"]).relative_to("dataset"))
        assert any(want in b["message"] and exp["reason"] in b["message"] for _, _, b in errors), (
            errors
        )
    else:  # junk is ignored: both demos list and accept corrections
        assert [r["id"] for r in client.get("/api/demos").json()] == ["demo_000", "demo_001"]
        assert all(s == 200 for r, s, _ in seen if r.endswith("/corrections")), seen
    assert client.get("/api/health").status_code == 200


def test_broken_raw_inputs_inside_a_served_dataset(corpus: Path, dataset: Path) -> None:
    """Bad snapshots/teleop dropped into served demos: no request fails with 5xx, the playback
    rebuild that reads the bad teleop fails as a job with the file named, the server serves on."""
    targets = {"demo_000": "truncated_rgb_png", "demo_001": "teleop_no_time_column"}
    shutil.rmtree(dataset / "demos/demo_000/snapshot", ignore_errors=True)
    shutil.copytree(corpus / targets["demo_000"] / "snapshot", dataset / "demos/demo_000/snapshot")
    bad_npz = dataset / "demos/demo_001/teleop.npz"
    shutil.copyfile(corpus / targets["demo_001"] / "teleop.npz", bad_npz)
    service = InspectorService(dataset)
    client = TestClient(create_api(service), raise_server_exceptions=False)
    seen = _sweep(client, list(targets))
    assert all(s < 500 for _, s, _ in seen), seen
    job_id = next(b["job"] for r, s, b in seen if r == "/api/demos/demo_001/corrections")
    job = service.jobs.get(job_id)
    assert job.wait(120)
    assert job.state == "failed" and str(bad_npz) in job.error and "missing array" in job.error
    assert client.get("/api/health").status_code == 200
    r = client.get("/api/demos/demo_001/revisions")
    assert r.status_code == 200 and len(r.json()) == 1  # the correction itself was saved


def test_server_refuses_to_start_on_a_foreign_dataset(corpus: Path) -> None:
    d = corpus / "dataset_json_wrong_format" / "dataset"
    r = CliRunner().invoke(cli_app, ["serve", str(d), "--port", "0", "--api-port", "0"])
    assert r.exit_code != 0
    assert "not a ropetwin dataset" in str(r.exception) + r.output
