"""The `ropetwin` console script: help works and start-up stays free of heavy imports."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("warp", "newton", "torch", "open3d", "viser", "ray")


def test_help_lists_subcommands() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "app", "--help"], capture_output=True, text=True, check=True
    ).stdout
    for name in ("version", "sim-demo"):
        assert name in out


def test_help_does_not_import_heavy_libraries() -> None:
    code = (
        "import sys\n"
        "from app.cli import app\n"
        "from typer.testing import CliRunner\n"
        "r = CliRunner().invoke(app, ['--help'])\n"
        "assert r.exit_code == 0, r.output\n"
        f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"imported at start-up: {out.stdout.strip()}"
