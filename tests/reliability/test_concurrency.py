"""Concurrency with small counts (the full 4 x 250 run is benchmarks/reliability_concurrency.py):
4 REST clients on one demo and on four demos, a viser tab connected meanwhile."""

from __future__ import annotations

import sys
from pathlib import Path

from reliability_helpers import build_dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from reliability_concurrency import run_mode  # noqa: E402


def test_four_clients_one_demo(tmp_path: Path) -> None:
    ds = build_dataset(tmp_path / "ds", n_demos=1, n_frames=6)
    res = run_mode(ds, ["demo_000"] * 4, n_edits=6, ws_clients=1)
    assert res["problems"] == []
    assert res["accepted"] == 24 and res["errors"] == 0
    assert res["conflicts_409"] > 0  # they really raced
    assert res["deliberate_stale_refused"] > 0 and res["deliberate_stale_accepted"] == 0
    assert res["websocket"]["errors"] == [] and res["websocket"]["frames_received_min"] > 0


def test_four_clients_four_demos(tmp_path: Path) -> None:
    ds = build_dataset(tmp_path / "ds", n_demos=4, n_frames=6)
    res = run_mode(ds, [f"demo_{i:03d}" for i in range(4)], n_edits=6, ws_clients=0)
    assert res["problems"] == []
    assert res["accepted"] == 24 and res["errors"] == 0
    assert res["conflicts_409"] == 0  # nobody else edits my demo
    assert res["deliberate_stale_refused"] > 0 and res["deliberate_stale_accepted"] == 0
