"""Crash safety with small counts (the full 200-kill run is benchmarks/reliability_crash.py):
SIGKILL the real server while corrections and exports are being saved."""

from __future__ import annotations

import sys
from pathlib import Path

from reliability_helpers import build_dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from reliability_crash import check_export, crash_corrections, crash_exports  # noqa: E402


def test_kills_during_corrections_lose_nothing_acknowledged(tmp_path: Path) -> None:
    ds = build_dataset(tmp_path / "ds", n_demos=2, n_frames=6)
    res = crash_corrections(ds, iterations=2, seed=3, max_delay=1.2, log=lambda *_: None)
    assert res["problems"] == [] and res["iterations_with_problems"] == 0
    assert res["acknowledged_revisions"] > 0  # the kills really hit a busy server
    assert res["dataset_opens_after"]
    on_disk = sum(res["revisions_on_disk"].values())
    assert on_disk >= res["acknowledged_revisions"]
    assert res["revisions_served_after"] == res["revisions_on_disk"]


def test_kills_during_exports_leave_no_visible_partial(tmp_path: Path) -> None:
    eds = build_dataset(tmp_path / "eds", n_demos=4, n_frames=30)
    res = crash_exports(eds, tmp_path / "exports", iterations=1, seed=5, log=lambda *_: None)
    assert res["rest_problems"] == [] and res["rest_completed_exports_valid"]
    assert res["cli_problems"] == []
    assert check_export(tmp_path / "exports" / "cli") == []
    assert check_export(tmp_path / "exports" / "ref") == []
