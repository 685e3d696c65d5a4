"""Append-only revisions: numbering, stale bases, restore, concurrent appends across processes."""

from __future__ import annotations

import json
import multiprocessing as mp
from pathlib import Path

import numpy as np
import pytest

from core.data.revisions import RevisionStore, StaleRevisionError


def _append(store: RevisionStore, base, author: str = "ana", k: float = 0.0):
    return store.append(
        base=base,
        author=author,
        edits=[{"op": "move_node", "node": 3, "delta": [0.0, 0.01, 0.0]}],
        skeleton=np.full((5, 3), k),
        crossings=[{"s_over": 0.3, "s_under": 0.6, "position": [0, 0, 0.01]}],
        particles=np.full((100, 3), k),
        code_version="test",
    )


def test_append_list_get_latest(tmp_path: Path) -> None:
    store = RevisionStore(tmp_path / "demo")
    assert store.latest() is None and store.list() == []
    r1 = _append(store, None, k=1.0)
    r2 = _append(store, 1, author="ben", k=2.0)
    assert (r1.number, r1.base, r2.number, r2.base) == (1, None, 2, 1)
    assert (tmp_path / "demo" / "revisions" / "000002.json").exists()
    got = RevisionStore(tmp_path / "demo").get(2)
    assert got.author == "ben" and got.code_version == "test" and got.time
    assert got.edits == [{"op": "move_node", "node": 3, "delta": [0.0, 0.01, 0.0]}]
    assert got.crossings[0]["s_under"] == 0.6
    np.testing.assert_array_equal(got.particles, np.full((100, 3), 2.0))
    np.testing.assert_array_equal(got.skeleton, np.full((5, 3), 2.0))
    assert [r.number for r in store.list()] == [1, 2] and store.latest().number == 2
    with pytest.raises(KeyError):
        store.get(7)


def test_stale_base_is_refused_and_writes_nothing(tmp_path: Path) -> None:
    store = RevisionStore(tmp_path / "demo")
    _append(store, None)
    _append(store, 1)
    for base in (None, 1, 5):
        with pytest.raises(StaleRevisionError) as err:
            _append(store, base)
        assert err.value.latest == 2 and err.value.base == base
    assert store.numbers() == [1, 2]


def test_restore_appends_a_copy(tmp_path: Path) -> None:
    store = RevisionStore(tmp_path / "demo")
    _append(store, None, k=1.0)
    _append(store, 1, k=2.0)
    r3 = store.restore(1, author="cy")
    assert r3.number == 3 and r3.edits == [{"op": "restore", "revision": 1}]
    np.testing.assert_array_equal(store.latest().particles, np.full((100, 3), 1.0))
    assert store.get(2).particles[0, 0] == 2.0  # history intact


def test_bad_input_and_corrupt_file(tmp_path: Path) -> None:
    store = RevisionStore(tmp_path / "demo")
    with pytest.raises(ValueError, match="particles"):
        store.append(None, "a", [], np.zeros((2, 3)), [], np.full((4, 3), np.nan), "v")
    with pytest.raises(ValueError, match="edits"):
        store.append(None, "a", ["x"], np.zeros((2, 3)), [], np.zeros((4, 3)), "v")
    assert store.numbers() == []
    _append(store, None)
    doc = json.loads(store.path(1).read_text())
    del doc["particles"]
    store.path(1).write_text(json.dumps(doc))
    from core.data.errors import DemoFormatError

    with pytest.raises(DemoFormatError, match="missing key 'particles'") as err:
        store.get(1)
    assert err.value.file.endswith("000001.json")


def _worker(demo: str, author: str, n: int) -> None:
    store = RevisionStore(demo)
    done = 0
    while done < n:
        try:
            _append(store, store.latest_number(), author=f"{author}-{done}")
            done += 1
        except StaleRevisionError:
            continue  # someone else got there first: re-read and retry, as the app does


def test_concurrent_appends_from_two_processes(tmp_path: Path) -> None:
    demo = str(tmp_path / "demo")
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_worker, args=(demo, a, 15)) for a in ("p", "q")]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    revs = RevisionStore(demo).list()
    assert [r.number for r in revs] == list(range(1, 31))
    assert [r.base for r in revs] == [None, *range(1, 30)]  # a strict chain, no forks
    authors = sorted(r.author for r in revs)
    assert authors == sorted([f"p-{i}" for i in range(15)] + [f"q-{i}" for i in range(15)])
    assert not [f for f in (tmp_path / "demo" / "revisions").iterdir() if f.suffix == ".tmp"]
