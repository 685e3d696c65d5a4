"""Skeleton correction operations: each edit does what it says and carries crossings along."""

from __future__ import annotations

import numpy as np
import pytest

from core.annotate.edit import EditableSkeleton, EditError
from core.annotate.lift import lift_over_strands


def _line(n: int = 11) -> np.ndarray:
    return np.stack([np.linspace(0, 1, n), np.zeros(n), np.zeros(n)], axis=1)


def _loop() -> tuple[np.ndarray, dict]:
    """A polyline that crosses itself once: segment 1 (x-axis) is crossed by segment 5."""
    nodes = np.array(
        [[-1, 0, 0], [0, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0], [1, 0.5, 0], [1, -1, 0]],
        dtype=float,
    )
    skel = EditableSkeleton.from_arclength(nodes, [])
    cum = skel.cumulative()
    s_a = (cum[1] + 1.0) / cum[-1]  # (1, 0) on segment 1
    s_b = (cum[5] + 0.5) / cum[-1]  # (1, 0) on segment 5
    return nodes, {"s_over": s_b, "s_under": s_a, "position": [1, 0, 0], "confidence": 0.4}


def test_roundtrip_keeps_crossings() -> None:
    nodes, c = _loop()
    skel = EditableSkeleton.from_arclength(nodes, [c])
    (out,) = skel.to_arclength()
    assert out["s_over"] == pytest.approx(c["s_over"]) and out["s_under"] == pytest.approx(
        c["s_under"]
    )
    assert out["position"] == pytest.approx([1, 0, 0])
    assert out["confidence"] == 0.4


def test_flip_swaps_over_and_under() -> None:
    nodes, c = _loop()
    skel = EditableSkeleton.from_arclength(nodes, [c])
    (f,) = skel.apply({"op": "flip", "crossing": 0}).to_arclength()
    assert f["s_over"] == pytest.approx(c["s_under"]) and f["s_under"] == pytest.approx(c["s_over"])
    assert skel.to_arclength()[0]["s_over"] == pytest.approx(c["s_over"])  # original unchanged


def test_move_insert_delete_keep_the_crossing_point() -> None:
    nodes, c = _loop()
    skel = EditableSkeleton.from_arclength(nodes, [c])
    moved = skel.apply({"op": "move", "node": 3, "position": [2.5, 1.5, 0.0]})
    assert moved.nodes[3] == pytest.approx([2.5, 1.5, 0.0])
    ins = skel.apply({"op": "insert", "segment": 1, "position": [0.5, 0.0, 0.0]})
    assert len(ins.nodes) == 8 and ins.nodes[2] == pytest.approx([0.5, 0, 0])
    assert ins.to_arclength()[0]["position"] == pytest.approx([1, 0, 0])
    mid = skel.apply({"op": "insert", "segment": 0})
    assert mid.nodes[1] == pytest.approx([-0.5, 0, 0])
    dele = skel.apply({"op": "delete", "node": 3})
    assert len(dele.nodes) == 6
    # The crossing stays at its 3D point; its arc-length fractions follow the new chain.
    assert dele.to_arclength()[0]["position"] == pytest.approx([1, 0, 0], abs=1e-9)
    end = skel.apply({"op": "delete", "node": 0})
    assert end.to_arclength()[0]["position"] == pytest.approx([1, 0, 0], abs=1e-9)


def test_repair_reverses_the_loop_and_removes_the_crossing() -> None:
    nodes, c = _loop()
    skel = EditableSkeleton.from_arclength(nodes, [c])
    rep = skel.apply({"op": "repair", "crossing": 0})
    assert rep.crossings == []
    assert len(rep.nodes) == len(nodes)
    assert rep.nodes[0] == pytest.approx(nodes[0]) and rep.nodes[-1] == pytest.approx(nodes[-1])
    # Nodes 2..5 are reversed: the chain now turns at the old crossing instead of passing it.
    assert rep.nodes[2:6] == pytest.approx(nodes[2:6][::-1])


@pytest.mark.parametrize(
    "edit",
    [
        {"op": "flip", "crossing": 1},
        {"op": "flip"},
        {"op": "move", "node": 99, "position": [0, 0, 0]},
        {"op": "move", "node": 1, "position": [0, float("nan"), 0]},
        {"op": "move", "node": True, "position": [0, 0, 0]},
        {"op": "insert", "segment": 10},
        {"op": "delete", "node": -1},
        {"op": "teleport"},
        "flip",
    ],
)
def test_bad_edits_are_refused(edit) -> None:
    nodes, c = _loop()
    with pytest.raises(EditError):
        EditableSkeleton.from_arclength(nodes, [c]).apply(edit)


def test_delete_keeps_three_nodes() -> None:
    skel = EditableSkeleton.from_arclength(_line(3), [])
    with pytest.raises(EditError, match="at least 3"):
        skel.apply({"op": "delete", "node": 1})


def test_apply_all_names_the_failing_edit() -> None:
    skel = EditableSkeleton.from_arclength(_line(), [])
    with pytest.raises(EditError, match="edit 1"):
        skel.apply_all([{"op": "insert", "segment": 0}, {"op": "delete", "node": 50}])


def test_lift_puts_the_over_strand_on_top() -> None:
    nodes, c = _loop()
    skel = EditableSkeleton.from_arclength(nodes, [c]).apply({"op": "flip", "crossing": 0})
    dense = EditableSkeleton.from_arclength(nodes, [])
    from core.data.polyline import resample_polyline as resample

    fine = resample(dense.nodes, 400)
    crossings = EditableSkeleton.from_arclength(fine, skel.to_arclength()).to_arclength()
    lifted = lift_over_strands(fine, crossings, radius=0.005, window=0.3)
    cum = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(lifted, axis=0), axis=1))])
    z = lambda s: np.interp(s * cum[-1], cum, lifted[:, 2])  # noqa: E731
    assert z(crossings[0]["s_over"]) >= z(crossings[0]["s_under"]) + 0.0099
    assert lifted[0, 2] == 0.0 and lifted[-1, 2] == 0.0  # far from the crossing: untouched
