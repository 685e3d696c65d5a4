"""docs/schemas/ holds the JSON Schemas of the file formats, generated from the pydantic models
the readers validate with: they must be current, and files our writers make must pass them."""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from jsonschema import Draft202012Validator

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "data"))


def _script():
    spec = importlib.util.spec_from_file_location("json_schemas", ROOT / "scripts/json_schemas.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_schemas_in_docs_are_current(tmp_path: Path, monkeypatch) -> None:
    mod = _script()
    for name, schema in mod.schemas().items():
        Draft202012Validator.check_schema(schema)
        assert (ROOT / "docs/schemas" / name).read_text() == mod.render(schema), (
            f"docs/schemas/{name} is out of date: run scripts/json_schemas.py"
        )
    stale = tmp_path / "schemas"
    shutil.copytree(ROOT / "docs/schemas", stale)
    doc = json.loads((stale / "meta.schema.json").read_text())
    doc["required"] = ["id"]  # as if the model had changed since
    (stale / "meta.schema.json").write_text(json.dumps(doc))
    monkeypatch.setattr(sys, "argv", ["json_schemas.py", "--check", "--out", str(stale)])
    assert mod.main() == 1


def _validator(name: str) -> Draft202012Validator:
    return Draft202012Validator(json.loads((ROOT / "docs/schemas" / name).read_text()))


def test_written_files_pass_their_schemas(tmp_path: Path) -> None:
    from data_helpers import build_dataset

    from core.policy.configuration_act import ACTConfig

    ds = build_dataset(tmp_path / "ds", demos=(("d0", "train"),), T=4)
    demo = ds.demo("d0")
    demo.revisions().append(
        None, "ana", [{"op": "flip", "crossing": 0}], np.zeros((3, 3)), [], np.ones((10, 3))
    )
    ACTConfig.tiny("vision").save(tmp_path / "config.json")
    files = {
        "dataset.schema.json": ds.path / "dataset.json",
        "meta.schema.json": demo.path / "meta.json",
        "cameras.schema.json": demo.snapshot_dir / "cameras.json",
        "revision.schema.json": demo.path / "revisions" / "000001.json",
        "act_config.schema.json": tmp_path / "config.json",
    }
    for schema, file in files.items():
        errors = list(_validator(schema).iter_errors(json.loads(file.read_text())))
        assert not errors, (file, [e.message for e in errors])
    rope = json.loads((ds.path / "dataset.json").read_text())["ropes"]["rope_a"]
    assert not list(_validator("rope_params.schema.json").iter_errors(rope))


@pytest.mark.parametrize(
    ("schema", "doc"),
    [
        ("dataset.schema.json", {"format": "ropetwin-dataset", "version": 2}),
        ("meta.schema.json", {"id": "d0", "split": "train"}),
        ("rope_params.schema.json", {"length": -1.0}),
        ("act_config.schema.json", {"variant": "lidar"}),
    ],
)
def test_bad_documents_fail_their_schemas(schema: str, doc: dict) -> None:
    assert list(_validator(schema).iter_errors(doc))
