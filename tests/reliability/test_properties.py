"""Property-based tests (hypothesis): the loaders and perception's `trace_mask` on random input
raise only the documented errors (DemoFormatError/SnapshotError, PerceptionError,
CheckpointMismatchError, EditError) - never anything else. The long, time-bounded fuzz run
over the same targets is benchmarks/fuzz_loaders.py."""

from __future__ import annotations

import numpy as np
import pytest
from fuzz_targets import FILE_TARGETS, Seeds, allowed_errors, mutate, trace
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

SETTINGS = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,  # the same examples every run; benchmarks/fuzz_loaders.py explores
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def seeds():
    s = Seeds()
    yield s
    s.close()


def _run(fn, *args) -> None:
    try:
        fn(*args)
    except allowed_errors():
        pass


@pytest.mark.parametrize("name", sorted(FILE_TARGETS))
def test_mutated_files_raise_only_documented_errors(seeds: Seeds, name: str) -> None:
    target = FILE_TARGETS[name]

    @SETTINGS
    @given(st.integers(0, 2**32 - 1))
    def check(seed: int) -> None:
        rng = np.random.default_rng(seed)
        _run(target, seeds, mutate(name, seeds.files[name], rng))

    check()


def test_random_bytes_everywhere(seeds: Seeds) -> None:
    @SETTINGS
    @given(st.sampled_from(sorted(FILE_TARGETS)), st.binary(max_size=400))
    def check(name: str, data: bytes) -> None:
        _run(FILE_TARGETS[name], seeds, data)

    check()


@settings(max_examples=60, deadline=None, derandomize=True)
@given(arrays(np.bool_, st.tuples(st.integers(1, 40), st.integers(1, 40))))
def test_trace_mask_on_random_pixels(mask: np.ndarray) -> None:
    _run(trace, mask)


@st.composite
def stroke_masks(draw) -> np.ndarray:
    """Masks that look more like ropes: random thick polylines, loops and blobs."""
    import cv2

    h = draw(st.integers(16, 96))
    w = draw(st.integers(16, 96))
    m = np.zeros((h, w), np.uint8)
    for _ in range(draw(st.integers(0, 4))):
        n = draw(st.integers(2, 8))
        pts = np.array(
            [[draw(st.integers(-10, w + 10)), draw(st.integers(-10, h + 10))] for _ in range(n)],
            np.int32,
        )
        cv2.polylines(m, [pts], draw(st.booleans()), 255, draw(st.integers(1, 9)))
    if draw(st.booleans()):
        cv2.circle(m, (w // 2, h // 2), draw(st.integers(1, 30)), 255, -1)
    return m > 0


@settings(max_examples=60, deadline=None, derandomize=True)
@given(stroke_masks())
def test_trace_mask_on_random_strokes(mask: np.ndarray) -> None:
    _run(trace, mask)


def test_trace_mask_edge_cases() -> None:
    from core.perception import PerceptionError

    for bad in (np.zeros((20, 20), bool), np.zeros((0, 0), bool), np.zeros((3, 4, 5, 6))):
        with pytest.raises(PerceptionError):
            trace(bad)
    _run(trace, np.ones((30, 30), bool))  # all rope: an answer or a PerceptionError
    _run(trace, np.ones((1, 50), bool))


@settings(max_examples=80, deadline=None, derandomize=True)
@given(
    st.lists(
        st.fixed_dictionaries(
            {"op": st.sampled_from(["flip", "move", "insert", "delete", "repair", "zap", 3])},
            optional={
                "crossing": st.one_of(st.integers(-3, 3), st.text(max_size=3), st.none()),
                "node": st.one_of(st.integers(-50, 50), st.floats(), st.booleans()),
                "segment": st.integers(-50, 50),
                "position": st.one_of(
                    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
                    st.text(max_size=4),
                ),
            },
        ),
        max_size=6,
    )
)
def test_random_edits_raise_only_edit_errors(edits: list[dict]) -> None:
    """What POST /corrections applies: EditError (REST 422) or a finite skeleton."""
    from reliability_helpers import rope_nodes

    from core.annotate.edit import EditableSkeleton, EditError

    nodes, crossings = rope_nodes(1.0, 0.005, n=12)
    skel = EditableSkeleton.from_arclength(nodes, crossings)
    try:
        out = skel.apply_all(edits)
    except EditError:
        return
    assert np.all(np.isfinite(out.nodes)) and len(out.nodes) >= 2
    for c in out.to_arclength():
        assert 0.0 <= c["s_over"] <= 1.0 and 0.0 <= c["s_under"] <= 1.0


@settings(max_examples=80, deadline=None, derandomize=True)
@given(
    st.integers(1, 30),
    st.sampled_from([np.nan, np.inf, -np.inf, 0.0, 1e300, -5.0, 2.0]),
    st.integers(0, 10_000),
)
def test_check_trajectory_rejects_or_cleans(n: int, special: float, seed: int) -> None:
    from core.data.errors import DemoFormatError
    from core.data.teleop import check_trajectory

    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 1, n)) if rng.random() < 0.7 else rng.uniform(0, 1, n)
    poses = rng.normal(size=(n, 16))
    poses[:, [7, 15]] = rng.uniform(0, 1, (n, 2))
    if rng.random() < 0.5:
        poses[rng.integers(n), rng.integers(16)] = special
    try:
        t2, p2 = check_trajectory(t, poses, "x.npz")
    except DemoFormatError as exc:
        assert "x.npz" in str(exc)
        return
    assert np.all(np.isfinite(p2)) and np.all(np.diff(t2) > 0)
    for sl in (slice(3, 7), slice(11, 15)):
        assert np.allclose(np.linalg.norm(p2[:, sl], axis=1), 1.0)
    assert p2[:, [7, 15]].min() >= 0.0 and p2[:, [7, 15]].max() <= 1.0
