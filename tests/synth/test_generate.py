"""Dataset plan (splits, ropes) and a tiny end-to-end generation the data store validates."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.synth.generate import HELD_OUT_ROPE, PRESETS, ROPE_IDS, get_preset, plan_dataset
from core.synth.knots import KNOT_CROSSINGS, find_crossings, make_layout
from core.synth.world import check_settled

TINY = dict(
    snapshot_size=(80, 60),
    n_views=2,
    wrist_size=(32, 32),
    duration_scale=0.35,
    settle_seconds=0.3,
    world_particles=60,
)


def test_paper_plan_matches_the_paper_split():
    specs = plan_dataset(PRESETS["paper"], seed=0)
    assert len(specs) == 96
    by_split = {s: [d for d in specs if d.split == s] for s in ("train", "val", "test")}
    assert [len(by_split[s]) for s in ("train", "val", "test")] == [64, 15, 17]
    assert {d.rope_id for d in by_split["test"]} == {HELD_OUT_ROPE}
    assert HELD_OUT_ROPE not in {d.rope_id for d in by_split["train"] + by_split["val"]}
    assert {d.rope_id for d in specs} == set(ROPE_IDS)
    for rope in ROPE_IDS:  # every rope sees several knot kinds
        assert len({d.kind for d in specs if d.rope_id == rope}) == 4
    assert len({d.seed for d in specs}) == 96 and len({d.demo_id for d in specs}) == 96
    assert [d.seed for d in plan_dataset(PRESETS["paper"], 0)] == [d.seed for d in specs]
    assert [d.seed for d in plan_dataset(PRESETS["paper"], 1)] != [d.seed for d in specs]


def test_sample_plan_uses_all_four_ropes():
    specs = plan_dataset(PRESETS["sample"], seed=0)
    assert len(specs) == 8
    assert sorted(d.rope_id for d in specs) == sorted(ROPE_IDS * 2)
    assert {d.split for d in specs if d.rope_id == HELD_OUT_ROPE} == {"test"}
    with pytest.raises(ValueError, match="unknown synth preset"):
        get_preset("huge")


def test_settling_check_rejects_a_changed_topology():
    rng = np.random.default_rng(0)
    lay = make_layout("loop", 0.8, 0.005, rng)
    assert check_settled(lay, lay.centerline, 0.005, (0.55, 0.4)) is None
    flipped = lay.centerline.copy()
    c = lay.crossings[0]
    # push the over strand down and the under strand up: over/under swapped
    s = np.linspace(0, 1, len(flipped))
    flipped[:, 2] = 0.005 + 0.012 * np.exp(-0.5 * ((s - c.s_under) / 0.02) ** 2)
    assert find_crossings(flipped)[0].s_over == pytest.approx(c.s_under, abs=0.01)
    assert "topology" in check_settled(lay, flipped, 0.005, (0.55, 0.4))
    off_table = lay.centerline + np.array([1.0, 0.0, 0.0])
    assert "edge" in check_settled(lay, off_table, 0.005, (0.55, 0.4))


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from core.synth.generate import generate_dataset

    out = tmp_path_factory.mktemp("synth") / "tiny"
    ds = generate_dataset(out, "sample", workers=1, seed=3, n_demos=1, progress=False, **TINY)
    return ds


def test_tiny_generation_opens_and_validates(tiny_dataset):
    from core.data.rope_params import RopeParams
    from core.data.snapshot import read_snapshot
    from core.data.store import Dataset
    from core.data.teleop import read_teleop

    ds = Dataset.open(tiny_dataset.path)
    infos = ds.list_demos()
    assert [i.id for i in infos] == ["synth_0000"]
    info = infos[0]
    assert info.source == "synthetic" and info.split == "train" and info.rope_id == "rope_a"
    assert set(ds.ropes) == set(ROPE_IDS)
    assert RopeParams.from_dict(ds.ropes["rope_a"]).n_particles == 100  # the twin's rope
    demo = ds.demo("synth_0000")
    snap = read_snapshot(demo.snapshot_dir)
    assert snap.camera_names == ["cam0", "cam1"]
    for cam in snap.camera_names:
        assert snap.rgb(cam).shape == (60, 80, 3)
        d = snap.depth(cam)
        assert d.dtype == np.float32 and (d > 0).mean() > 0.5
        assert snap.mask(cam) is not None and snap.mask(cam).any()
    poses = demo.poses()
    T = len(poses)
    assert poses.shape == (T, 16) and info.n_frames == T and T > 20
    np.testing.assert_allclose(np.diff(demo.times()), 1 / 30, atol=1e-9)
    # the raw 100 Hz recording is kept and resamples to the stored 30 Hz poses
    t_raw, p_raw = read_teleop(demo.path / "teleop_raw.npz")
    assert np.mean(np.diff(t_raw)) == pytest.approx(0.01, rel=0.01)
    np.testing.assert_allclose(np.interp(demo.times(), t_raw, p_raw[:, 0]), poses[:, 0], atol=1e-6)
    assert demo.wrist_depth_cameras() == ["left", "right"]
    for cam in ("left", "right"):
        frames = demo.wrist_frames(cam)
        assert frames.shape == (T, 32, 32, 3) and frames.dtype == np.uint8
        depth = demo.wrist_depth(cam)  # same cameras, 16-bit millimetres, 0 = none
        assert depth.shape == (T, 32, 32) and depth.dtype == np.uint16
        assert (depth > 0).mean() > 0.5 and 20 < np.median(depth[depth > 0]) < 1500
    # ground truth
    centerline = demo.ground_truth("centerline")
    world = demo.ground_truth("world_particles")
    assert centerline.shape == (60, 3) and world.shape == (T, 60, 3)
    np.testing.assert_allclose(world[0], centerline, atol=1e-6)
    assert demo.ground_truth("particles100").shape == (100, 3)
    crossings = demo.ground_truth("crossings")
    assert len(crossings) == KNOT_CROSSINGS[info.extra["knot"]] == info.extra["n_crossings"]
    recomputed = find_crossings(centerline.astype(np.float64))
    for c, r in zip(crossings, recomputed, strict=True):
        assert c["s_over"] == pytest.approx(r.s_over) and c["s_under"] == pytest.approx(r.s_under)
    events = demo.ground_truth("grasp_events")
    assert any(e["type"] == "grasp" for e in events)
    layout = demo.ground_truth("layout")
    assert layout["kind"] == info.extra["knot"]
    json.dumps(demo.ground_truth("operator"))


def test_generation_is_deterministic_and_resumable(tiny_dataset, tmp_path):
    from core.data.store import Dataset
    from core.synth.generate import generate_dataset

    again = generate_dataset(
        tmp_path / "again", "sample", workers=1, seed=3, n_demos=1, progress=False, **TINY
    )
    a, b = tiny_dataset.demo("synth_0000"), again.demo("synth_0000")
    np.testing.assert_array_equal(a.poses(), b.poses())
    np.testing.assert_allclose(
        a.ground_truth("centerline"), b.ground_truth("centerline"), atol=1e-6
    )
    # a second run over an existing dataset keeps the demo (nothing regenerated)
    before = (b.path / "meta.json").read_text()
    seen = []
    generate_dataset(
        tmp_path / "again", "sample", seed=3, n_demos=1, progress=False, on_demo=seen.append, **TINY
    )
    assert seen == [] and (b.path / "meta.json").read_text() == before
    assert len(Dataset.open(tmp_path / "again")) == 1


def test_cli_rejects_bad_options(tmp_path):
    from typer.testing import CliRunner

    from app.cli import app

    r = CliRunner().invoke(app, ["synth", str(tmp_path / "x"), "--preset", "huge"])
    assert r.exit_code != 0 and "unknown preset" in r.output
    r = CliRunner().invoke(app, ["synth", str(tmp_path / "x"), "--wrist-size", "big"])
    assert r.exit_code != 0 and "WxH" in r.output
    assert not (tmp_path / "x").exists()
