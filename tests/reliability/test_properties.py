"""Property-based tests (hypothesis): the loaders and perception's `trace_mask` on random input
raise only the documented errors (DemoFormatError/SnapshotError, PerceptionError,
CheckpointMismatchError, EditError) - never anything else - and random valid input loads, to
what was written. The long, time-bounded fuzz run over the same targets is
benchmarks/fuzz_loaders.py.

Every run draws new examples (no fixed derandomized set) from hypothesis's seeded generator; a
failure prints the example and a `@reproduce_failure` blob, and `pytest --hypothesis-seed N`
repeats a whole run. Example counts stay small so the suite's time stays bounded.
"""

from __future__ import annotations

import numpy as np
import pytest
from fuzz_targets import FILE_TARGETS, Seeds, allowed_errors, mutate, trace
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays


def varied(max_examples: int) -> settings:
    """Random (not derandomized) examples, no example database left in the work tree."""
    return settings(
        max_examples=max_examples,
        deadline=None,
        derandomize=False,
        database=None,
        print_blob=True,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )


SETTINGS = varied(40)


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
def test_the_valid_seed_files_load(seeds: Seeds, name: str) -> None:
    """The unmutated file loads without any error: a loader that refused everything would
    pass every "raises only documented errors" test below, but not this one."""
    FILE_TARGETS[name](seeds, seeds.files[name])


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


@varied(60)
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


@varied(60)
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


@varied(80)
@given(
    st.lists(
        st.fixed_dictionaries(
            {"op": st.sampled_from(["flip", "move", "insert", "delete", "repair", "zap", 3])},
            optional={
                "crossing": st.one_of(st.integers(-3, 3), st.text(max_size=3), st.none()),
                # mostly indices that exist (so deletes and moves apply), some that do not
                "node": st.one_of(
                    st.integers(0, 4), st.integers(-50, 50), st.floats(), st.booleans()
                ),
                "segment": st.one_of(st.integers(0, 4), st.integers(-50, 50)),
                "position": st.one_of(
                    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
                    st.text(max_size=4),
                ),
            },
        ),
        max_size=6,
    ),
    st.sampled_from([3, 4, 5, 12]),
)
@example([{"op": "delete", "node": 1}], 3)  # the rule's edge, tried on every run
@example(
    [{"op": "insert", "segment": 0}, {"op": "delete", "node": 0}, {"op": "delete", "node": 0}], 3
)
def test_random_edits_raise_only_edit_errors(edits: list[dict], n_nodes: int) -> None:
    """What POST /corrections applies: EditError (REST 409/422) or a finite skeleton of at
    least 3 nodes (the rule deletes keep), from skeletons small enough for deletes to reach it."""
    from reliability_helpers import rope_nodes

    from core.annotate.edit import EditableSkeleton, EditError

    nodes, crossings = rope_nodes(1.0, 0.005, n=n_nodes)
    skel = EditableSkeleton.from_arclength(nodes, crossings if n_nodes >= 12 else [])
    try:
        out = skel.apply_all(edits)
    except EditError:
        return
    assert np.all(np.isfinite(out.nodes)) and len(out.nodes) >= 3
    for c in out.to_arclength():
        assert 0.0 <= c["s_over"] <= 1.0 and 0.0 <= c["s_under"] <= 1.0


@varied(80)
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


# ----------------------------------------------------------------------------- valid inputs
def _unit_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """n xyzw quaternions along a smooth random rotation path (what a teleop arm records)."""
    from scipy.spatial.transform import Rotation

    axis = rng.normal(size=3)
    angles = np.linspace(0.0, rng.uniform(0.0, 2.5), n)
    start = Rotation.random(random_state=int(rng.integers(2**31)))
    return (Rotation.from_rotvec(angles[:, None] * axis / np.linalg.norm(axis)) * start).as_quat()


@varied(25)
@given(
    st.integers(2, 60),
    st.floats(20.0, 200.0),
    st.floats(0.0, 1e4),
    st.sampled_from([".csv", ".npz"]),
    st.integers(0, 2**32 - 1),
)
def test_valid_teleop_recordings_load(n: int, rate: float, t0: float, suffix: str, seed: int):
    """Any valid recording (2+ samples, any rate and start time, unit quaternions, openness in
    [0, 1]) loads, resampled onto the 30 Hz grid from its first sample."""
    import tempfile
    from pathlib import Path

    from make_bad_corpus import write_csv

    from core.data.teleop import import_teleop

    rng = np.random.default_rng(seed)
    t = t0 + np.arange(n) / rate
    poses = np.zeros((n, 16))
    for b in (0, 8):
        poses[:, b : b + 3] = rng.uniform(-0.5, 0.5, 3) + np.cumsum(rng.normal(0, 0.01, (n, 3)), 0)
        poses[:, b + 3 : b + 7] = _unit_quaternions(rng, n)
        poses[:, b + 7] = rng.uniform(0.0, 1.0, n)
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / f"teleop{suffix}"
        if suffix == ".csv":
            write_csv(f, t, poses)
        else:
            np.savez(f, t=t, poses=poses)
        grid, out = import_teleop(f)
    frames = int(np.floor((t[-1] - t[0]) * 30.0 + 1e-9)) + 1
    assert out.shape == (frames, 16) and len(grid) == frames
    np.testing.assert_allclose(grid, np.minimum(np.arange(frames) / 30.0, t[-1] - t[0]), atol=1e-6)
    for b in (0, 8):
        for j in (0, 1, 2, 7):  # positions and openness: linear between the samples
            want = np.interp(t[0] + grid, t, poses[:, b + j])
            np.testing.assert_allclose(out[:, b + j], want, atol=1e-6)
        q = out[:, b + 3 : b + 7]
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
        assert abs(np.dot(q[0], poses[0, b + 3 : b + 7])) == pytest.approx(1.0, abs=1e-6)


@varied(20)
@given(st.integers(1, 3), st.integers(0, 2**32 - 1))
def test_valid_camera_files_load(n_cams: int, seed: int) -> None:
    """Any valid cameras.json (rigid T_world_cam of any rotation, positive focal lengths, the
    principal point anywhere, any depth scale) with matching images reads back to what was
    written, depth to within one depth unit."""
    import tempfile
    from pathlib import Path

    from scipy.spatial.transform import Rotation

    from core.data.snapshot import CameraInfo, read_snapshot, write_snapshot

    rng = np.random.default_rng(seed)
    cams, rgb, depth = [], {}, {}
    for i in range(n_cams):
        w, h = int(rng.integers(4, 24)), int(rng.integers(4, 24))
        K = np.array(
            [
                [rng.uniform(20, 3000), 0.0, rng.uniform(0, w)],
                [0.0, rng.uniform(20, 3000), rng.uniform(0, h)],
                [0.0, 0.0, 1.0],
            ]
        )
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
        T[:3, 3] = rng.uniform(-2, 2, 3)
        scale = float(rng.choice([1000.0, 5000.0, 4000.0, 256.0]))
        cams.append(CameraInfo(f"cam{i}", w, h, K, T, scale))
        rgb[f"cam{i}"] = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        depth[f"cam{i}"] = np.where(rng.random((h, w)) < 0.1, 0.0, rng.uniform(0.1, 3.0, (h, w)))
    with tempfile.TemporaryDirectory() as tmp:
        write_snapshot(Path(tmp) / "snap", cams, rgb, depth, None)
        snap = read_snapshot(Path(tmp) / "snap")
        assert snap.camera_names == [c.name for c in cams]
        for c in cams:
            got = snap.camera(c.name)
            np.testing.assert_allclose(got.K, c.K, rtol=1e-12)
            np.testing.assert_allclose(got.T_world_cam, c.T_world_cam, atol=1e-12)
            assert (got.width, got.height, got.depth_scale) == (c.width, c.height, c.depth_scale)
            np.testing.assert_array_equal(snap.rgb(c.name), rgb[c.name])
            err = np.abs(snap.depth(c.name) - depth[c.name])
            assert err.max() <= 0.5 / c.depth_scale + 1e-6
            assert snap.mask(c.name) is None


@varied(15)
@given(st.integers(3, 60), st.integers(3, 150), st.integers(0, 2**32 - 1))
def test_valid_revisions_load(template_dataset, n_nodes: int, n_particles: int, seed: int) -> None:
    """A valid revision (a skeleton of 3+ finite nodes, finite (N, 3) particles) appended to a
    demo is what the dataset then gives as its starting rope."""
    import shutil
    import tempfile
    from pathlib import Path

    from core.data.store import Dataset
    from core.perception.derived import initial_particles

    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as tmp:
        ds_dir = Path(tmp) / "ds"
        shutil.copytree(template_dataset, ds_dir)
        demo = Dataset.open(ds_dir).demo("demo_000")
        particles = rng.uniform(-0.5, 0.5, (n_particles, 3))
        rev = demo.revisions().append(
            None,
            "fuzz",
            [{"op": "flip", "crossing": 0}],
            rng.normal(size=(n_nodes, 3)),
            [],
            particles,
        )
        again = Dataset.open(ds_dir).demo("demo_000")
        assert again.revisions().numbers() == [rev.number]
        np.testing.assert_allclose(initial_particles(again), particles, atol=1e-12)
        assert len(again.revisions().get(rev.number).skeleton) == n_nodes


@st.composite
def single_strokes(draw) -> tuple[np.ndarray, np.ndarray]:
    """One rope lying in view without touching itself: a thick smooth open curve."""
    import cv2

    h, w = draw(st.integers(48, 96)), draw(st.integers(48, 96))
    width = draw(st.integers(3, 7))
    amp = draw(st.floats(0.0, 0.3)) * h
    waves = draw(st.floats(0.0, 1.5))
    phase = draw(st.floats(0.0, 6.3))
    x = np.linspace(8, w - 9, 80)
    y = h / 2 + amp * np.sin(2 * np.pi * waves * (x - 8) / (w - 17) + phase)
    pts = np.stack([x, y], 1)
    m = np.zeros((h, w), np.uint8)
    cv2.polylines(m, [np.round(pts).astype(np.int32)], False, 255, width)
    return m > 0, pts


@varied(30)
@given(single_strokes())
def test_trace_mask_finds_a_single_rope(stroke) -> None:
    """A valid mask of one rope gives one path running from one end of it to the other."""
    from core.perception import trace_mask

    mask, pts = stroke
    paths = trace_mask(mask)
    assert len(paths) == 1, [len(p) for p in paths]
    p = np.asarray(paths[0], dtype=float)
    ends = sorted([p[0], p[-1]], key=lambda q: q[0])
    assert np.linalg.norm(ends[0] - pts[0]) < 8 and np.linalg.norm(ends[1] - pts[-1]) < 8


def test_a_cloud_count_of_infinity_is_a_clear_error(seeds: Seeds) -> None:
    """Found by this file's fuzz: `"n_points": Infinity` in perception.json (JSON as Python
    writes it) raised OverflowError; it is a documented error naming the file and the key."""
    import json

    doc = json.loads(seeds.files["perception.json"])
    doc["cloud"]["n_points"] = float("inf")
    with pytest.raises(allowed_errors(), match=r"perception\.json: cloud\.n_points must be an"):
        FILE_TARGETS["perception.json"](seeds, json.dumps(doc).encode())
