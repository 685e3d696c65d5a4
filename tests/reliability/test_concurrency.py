"""Concurrency with small counts (the full 4 x 250 run is benchmarks/reliability_concurrency.py):
2 REST clients and 2 viser tabs (Flip + Apply through the GUI messages) on one demo and on four
demos; every accepted edit is in the log once, stale bases are refused, the log replays; and a
collision forced by a barrier, with one certain outcome."""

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
    check_common(res)  # how often they happened to collide is timing; the outcome is not


def test_two_clients_posting_on_one_base_exactly_one_wins(tmp_path: Path) -> None:
    """A collision made certain, not hoped for: both clients read the same latest revision,
    then post on it together (released by a barrier). Whatever the order the server takes them
    in, one is saved and the other gets 409 stale_revision, and only the winner is in the log."""
    import threading

    import httpx
    from reliability_helpers import move_edit, start_server

    ds = build_dataset(tmp_path / "ds", n_demos=1, n_frames=6)
    server = start_server(ds)
    try:
        url = f"{server.api_url}/api/demos/demo_000"
        ready = threading.Barrier(2, timeout=60)
        answers: dict[str, httpx.Response] = {}

        def client(name: str, node: int) -> None:
            with httpx.Client(timeout=60) as h:
                base = h.get(url).json()["revision"]
                ready.wait()
                body = {"base": base, "author": name, "edits": [move_edit(node, node)]}
                answers[name] = h.post(f"{url}/corrections", json=body)

        threads = [threading.Thread(target=client, args=a) for a in (("ann", 3), ("bob", 7))]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        codes = sorted(r.status_code for r in answers.values())
        assert codes == [200, 409], {n: r.text for n, r in answers.items()}
        (winner,) = [n for n, r in answers.items() if r.status_code == 200]
        (loser,) = [r for r in answers.values() if r.status_code == 409]
        assert loser.json()["error"] == "stale_revision"
        revs = httpx.get(f"{url}/revisions", timeout=30).json()
        assert [(r["number"], r["author"]) for r in revs] == [(1, winner)]
    finally:
        server.stop()


def test_two_rest_two_tabs_four_demos(tmp_path: Path) -> None:
    ds = build_dataset(tmp_path / "ds", n_demos=4, n_frames=6)
    res = run_mode(ds, [f"demo_{i:03d}" for i in range(4)], n_edits=N, tabs=2)
    check_common(res)
    assert res["conflicts_409"] == 0  # nobody else edits my demo
