"""The import rules (pyproject.toml [tool.importlinter]) are checked: `lint-imports` reports a
contract BROKEN when a temp copy of the tree gets a forbidden import or an import cycle, each
made inside a function (grimp counts those too)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")

GROUND = "core.data is the ground: it imports no other core package"
NO_APP = "core never imports app"
PERCEPTION = "core.perception imports only core.data (of core)"
SIM = "core.sim imports neither core.perception nor core.policy"
ACYCLIC = "no import cycles in core or app (between sibling modules or packages, at any depth)"
APP_LAYERS = (
    "app's layers (every module placed): the CLI > launch > ui (viser) > server (the service)"
)
SERVER = "app.server is the service: it never imports app.ui, app.launch, app.cli nor viser"
UI = "app.ui draws and asks the service: it imports no newton or warp itself"

# (file to change, the import added inside a function, contract it breaks, what the report names)
BREAKS = {
    "data-imports-sim": (
        "core/data/store.py",
        "from core.sim.playback import PlaybackResult",
        GROUND,
        "core.data.store -> core.sim.playback",
    ),
    "core-imports-app": (
        "core/pipeline.py",
        "from app.server.jobs import JobRunner",
        NO_APP,
        "core.pipeline -> app.server.jobs",
    ),
    "perception-imports-sim": (
        "core/perception/derived.py",
        "from core.sim.derived import read_playback",
        PERCEPTION,
        "core.perception.derived -> core.sim.derived",
    ),
    "sim-imports-policy": (
        "core/sim/playback.py",
        "from core.policy.configuration_act import ACTConfig",
        SIM,
        "core.sim.playback -> core.policy.configuration_act",
    ),
    "cycle-in-data": (
        "core/data/atomic.py",
        "from core.data import store",
        ACYCLIC,
        "No cycles are allowed in core.data.",
    ),
    "server-imports-ui": (
        "app/server/service.py",
        "from app.ui.tab import Tab",
        SERVER,
        "app.server.service -> app.ui.tab",
    ),
    "server-imports-viser": (
        "app/server/jobs.py",
        "import viser",
        SERVER,
        "app.server.jobs -> viser",
    ),
    "ui-imports-warp": (
        "app/ui/tab.py",
        "import warp",
        UI,
        "app.ui.tab -> warp",
    ),
    "ui-imports-launch": (
        "app/ui/viewer.py",
        "from app.launch import launch",
        APP_LAYERS,
        "app.ui.viewer -> app.launch",
    ),
    "cycle-in-ui": (
        "app/ui/widgets.py",
        "from app.ui.tab import Tab",
        ACYCLIC,
        "No cycles are allowed in app.ui.",
    ),
}


def _copy_tree(dest: Path) -> Path:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in ("core", "app"):
        shutil.copytree(ROOT / name, dest / name, ignore=ignore)
    shutil.copy(ROOT / "pyproject.toml", dest / "pyproject.toml")
    return dest


def _lint(root: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(LINT), "--no-cache"],
        cwd=root,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=300,
    )


def _status(report: str, contract: str) -> str:
    """KEPT or BROKEN as the report's contract list says (names may wrap onto two lines)."""
    flat = " ".join(report.split())
    for status in ("KEPT", "BROKEN"):
        if f"{contract} {status}" in flat:
            return status
    raise AssertionError(f"contract {contract!r} not in the report:\n{report}")


@pytest.fixture(scope="module")
def clean_report(tmp_path_factory) -> str:
    r = _lint(_copy_tree(tmp_path_factory.mktemp("clean")))
    return r.stdout + r.stderr


@pytest.mark.parametrize("case", sorted(BREAKS))
def test_a_forbidden_import_breaks_its_contract(case: str, clean_report: str, tmp_path) -> None:
    file, statement, contract, named = BREAKS[case]
    assert _status(clean_report, contract) == "KEPT"
    assert named not in clean_report
    root = _copy_tree(tmp_path)
    with open(root / file, "a", encoding="utf-8") as f:
        f.write(f"\n\ndef _deliberately_broken():\n    {statement}\n")
    r = _lint(root)
    report = r.stdout + r.stderr
    assert r.returncode != 0, report
    assert _status(report, contract) == "BROKEN"
    assert named in report, report
