"""Replacing an export is never a moment without one: the atomic swap, and the recovery of
an overwrite killed between its two renames where the swap is not available."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from core.data.atomic import exchange_paths
from core.export.swap import MANIFEST, recover_interrupted_export


def _folder(path: Path, tag: str) -> Path:
    path.mkdir()
    (path / MANIFEST).write_text(json.dumps({"tag": tag}))
    return path


def test_exchange_swaps_two_folders(tmp_path: Path) -> None:
    a, b = _folder(tmp_path / "a", "new"), _folder(tmp_path / "b", "old")
    if not exchange_paths(a, b):
        pytest.skip("renameat2(RENAME_EXCHANGE) is not available on this system")
    assert json.loads((b / MANIFEST).read_text())["tag"] == "new"
    assert json.loads((a / MANIFEST).read_text())["tag"] == "old"


def test_exchange_of_a_missing_path_raises(tmp_path: Path) -> None:
    a = _folder(tmp_path / "a", "x")
    try:
        swapped = exchange_paths(a, tmp_path / "missing")
    except FileNotFoundError:
        return
    assert not swapped  # no atomic swap on this system: nothing changed
    assert (a / MANIFEST).exists()


def test_recover_restores_the_export_a_killed_overwrite_set_aside(tmp_path: Path) -> None:
    out = tmp_path / "export"
    _folder(tmp_path / ".export.old-1a2b3c4d", "previous")
    assert recover_interrupted_export(out) is True
    assert json.loads((out / MANIFEST).read_text())["tag"] == "previous"
    assert not list(tmp_path.glob(".export.old-*"))


def test_recover_leaves_a_present_export_and_drops_stale_copies(tmp_path: Path) -> None:
    out = _folder(tmp_path / "export", "current")
    _folder(tmp_path / ".export.old-00000000", "stale")
    assert recover_interrupted_export(out) is False
    assert json.loads((out / MANIFEST).read_text())["tag"] == "current"
    assert not list(tmp_path.glob(".export.old-*"))


def test_recover_ignores_a_set_aside_folder_that_is_no_export(tmp_path: Path) -> None:
    (tmp_path / ".export.old-deadbeef").mkdir()  # no manifest: not a finished export
    assert recover_interrupted_export(tmp_path / "export") is False
    assert not (tmp_path / "export").exists()


def _tmp_export(parent: Path, pid: int, host: str | None = None, out: str = "export") -> Path:
    from core.export.swap import HOST_TAG

    tmp = parent / f".{out}.tmp-{host or HOST_TAG}-{pid}-0123abcd"
    tmp.mkdir()
    (tmp / "half-written.parquet").write_bytes(b"x")
    return tmp


def test_recover_drops_temp_folders_of_dead_writers_only(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        check=True,
        capture_output=True,
        text=True,
    )
    dead = _tmp_export(tmp_path, int(done.stdout))
    alive = _tmp_export(tmp_path, os.getppid())  # a running process: maybe still writing
    elsewhere = _tmp_export(tmp_path, int(done.stdout) + 1, host="ffffffff")
    sibling = _tmp_export(tmp_path, int(done.stdout), out="another")  # killed, beside OUT
    recover_interrupted_export(tmp_path / "export")
    assert not dead.exists() and not sibling.exists()
    assert alive.exists() and elsewhere.exists()


def test_recover_drops_an_unowned_temp_folder_only_when_old(tmp_path: Path) -> None:
    import os
    import time

    from core.export.swap import ORPHAN_AGE_S

    young, old = tmp_path / ".export.tmp-young", tmp_path / ".export.tmp-old"
    young.mkdir()
    old.mkdir()
    then = time.time() - ORPHAN_AGE_S - 60
    os.utime(old, (then, then))
    recover_interrupted_export(tmp_path / "export")
    assert young.exists() and not old.exists()
