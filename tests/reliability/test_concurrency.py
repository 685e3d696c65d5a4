"""Concurrency with small counts (the full 4 x 250 run is benchmarks/reliability_concurrency.py):
2 REST clients and 2 viser tabs (Flip + Apply through the GUI messages) on one demo and on four
demos; every accepted edit is in the log once, stale bases are refused, the log replays."""

from __future__ import annotations

import sys
from pathlib import Path

from reliability_helpers import build_dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from reliability_concurrency import run_mode  # noqa: E402

N = 5  # accepted edits per client; the 5th of each is sent on a deliberately stale base


def check_common(res: dict) -> None:
    assert res["problems"] == []
    assert res["accepted"] == 4 * N and res["errors"] == 0
    rest, tab = res["per_kind"]["rest"], res["per_kind"]["tab"]
    assert rest["clients"] == 2 and tab["clients"] == 2
    assert rest["accepted"] == 2 * N and tab["accepted"] == 2 * N
    for kind in (rest, tab):  # stale bases refused (409 / "Someone saved first"), never saved
        assert kind["deliberate_stale_refused"] > 0 and kind["deliberate_stale_accepted"] == 0
    # a refused Apply keeps the tab's pending edit (visible, to redo), it is not dropped silently
    assert res["tab_refused_edit_kept"] == tab["conflicts_409"] + tab["deliberate_stale_refused"]


def test_two_rest_two_tabs_one_demo(tmp_path: Path) -> None:
    ds = build_dataset(tmp_path / "ds", n_demos=1, n_frames=6)
    res = run_mode(ds, ["demo_000"] * 4, n_edits=N, tabs=2)
    check_common(res)
    assert res["conflicts_409"] > 0  # they really raced


def test_two_rest_two_tabs_four_demos(tmp_path: Path) -> None:
    ds = build_dataset(tmp_path / "ds", n_demos=4, n_frames=6)
    res = run_mode(ds, [f"demo_{i:03d}" for i in range(4)], n_edits=N, tabs=2)
    check_common(res)
    assert res["conflicts_409"] == 0  # nobody else edits my demo
