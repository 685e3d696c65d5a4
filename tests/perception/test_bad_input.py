"""Bad input: a clear PerceptionError saying which and why, or a result with warnings."""

import shutil

import numpy as np
import pytest
from perception_helpers import render_layout

from core.perception import PerceptionError, load_snapshot, perceive


def _cameras(snap_dir):
    from core.data.snapshot import read_snapshot

    return read_snapshot(snap_dir).cameras


def _rewrite(src, dst, depth_fn=None, mask_fn=None, keep=None):
    """Copy a snapshot, changing depth/mask per camera through the given functions."""
    from core.data.snapshot import write_snapshot

    snap = load_snapshot(src)
    cams = [c for c in snap.cameras if keep is None or c.name in keep]
    rgb = {c.name: snap.rgb(c.name) for c in cams}
    depth = {c.name: snap.depth(c.name) for c in cams}
    mask = {c.name: snap.mask(c.name) for c in cams}
    if depth_fn:
        depth = {k: depth_fn(k, v) for k, v in depth.items()}
    if mask_fn:
        mask = {k: mask_fn(k, v) for k, v in mask.items()}
    write_snapshot(dst, cams, rgb, depth, mask)
    return dst


def test_all_zero_depth(snapshots, tmp_path):
    d = _rewrite(snapshots["s_curve"], tmp_path / "s", depth_fn=lambda k, v: np.zeros_like(v))
    with pytest.raises(PerceptionError, match="all zero in every view") as ei:
        perceive(load_snapshot(d))
    assert ei.value.stage == "fusion"


def test_one_view_all_zero_is_a_warning(snapshots, tmp_path):
    d = _rewrite(
        snapshots["s_curve"],
        tmp_path / "s",
        depth_fn=lambda k, v: np.zeros_like(v) if k == "cam1" else v,
    )
    res = perceive(load_snapshot(d), segmenter="plane")
    assert any("cam1" in w and "all zero" in w for w in res.diagnostics.warnings)
    assert res.diagnostics.info["n_views"] == 3


def test_no_table_plane(snapshots, tmp_path):
    rng = np.random.default_rng(0)
    d = _rewrite(
        snapshots["s_curve"],
        tmp_path / "s",
        depth_fn=lambda k, v: rng.uniform(0.2, 2.0, v.shape).astype(np.float32),
    )
    with pytest.raises(PerceptionError, match="no table plane"):
        perceive(load_snapshot(d))


def test_empty_masks(snapshots, tmp_path):
    d = _rewrite(snapshots["s_curve"], tmp_path / "s", mask_fn=lambda k, v: np.zeros_like(v))
    with pytest.raises(PerceptionError, match="mask.png is empty") as ei:
        perceive(load_snapshot(d), segmenter="mask")
    assert ei.value.stage == "segmentation"


def test_nothing_on_the_table(tmp_path):
    from core.data.snapshot import CameraInfo, write_snapshot
    from core.synth.render import default_wrist_cameras, render_views, table_mesh

    cams = default_wrist_cameras(2, width=320, height=240)
    views = render_views([table_mesh()], cams, rng=np.random.default_rng(0))
    infos = [CameraInfo(c.name, c.width, c.height, c.K, c.T_world_cam, c.depth_scale) for c in cams]
    write_snapshot(
        tmp_path / "s",
        infos,
        {k: v[0] for k, v in views.items()},
        {k: v[1] for k, v in views.items()},
    )
    with pytest.raises(PerceptionError, match="no rope"):
        perceive(load_snapshot(tmp_path / "s"), segmenter="plane")


def test_single_view_gives_result_with_warning(snapshots, tmp_path):
    d = _rewrite(snapshots["loop"], tmp_path / "s", keep={"cam0"})
    res = perceive(load_snapshot(d), segmenter="plane")
    assert any("single view" in w for w in res.diagnostics.warnings)
    assert res.particles.shape == (100, 3)


def test_rope_partly_outside_all_views(layouts, tmp_path):
    from core.synth.render import default_wrist_cameras

    lay = layouts["s_curve"]
    shifted = type(lay)(lay.kind, lay.centerline + np.array([0.25, 0.0, 0.0]), [], lay.radius)
    cams = default_wrist_cameras(2, width=320, height=240, hfov_deg=50.0, distance=0.45)
    d = render_layout(tmp_path, "out", shifted, cameras=cams)
    res = perceive(load_snapshot(d), segmenter="plane")
    assert any("edge of every view" in w for w in res.diagnostics.warnings)


def test_unknown_segmenter(snapshots):
    with pytest.raises(PerceptionError, match="unknown segmenter"):
        perceive(load_snapshot(snapshots["s_curve"]), segmenter="magic")


def test_sam2_without_package_or_checkpoint_is_clear(snapshots, tmp_path):
    try:
        import sam2  # noqa: F401

        has_sam2 = True
    except ImportError:
        has_sam2 = False
    snap = load_snapshot(snapshots["s_curve"])
    with pytest.raises(PerceptionError) as ei:
        perceive(snap, segmenter="sam2", sam2_checkpoint=tmp_path / "missing.pt")
    msg = str(ei.value)
    assert ("checkpoint file not found" in msg) if has_sam2 else ("`sam2` package" in msg)


@pytest.mark.slow
def test_sam2_plumbing_with_a_random_tiny_model(snapshots, tmp_path):
    """Real SAM2 loading from a local checkpoint file and prompting, on random weights."""
    pytest.importorskip("sam2", reason="the optional `sam2` package is not installed")
    import torch
    from sam2.build_sam import build_sam2

    from core.perception.fusion import fit_table_plane, load_views
    from core.perception.segmentation import make_segmenter, sam2_config_for

    cfg = "configs/sam2.1/sam2.1_hiera_t.yaml"
    ckpt = tmp_path / "sam2.1_hiera_tiny.pt"
    assert sam2_config_for(ckpt) == cfg
    torch.manual_seed(0)
    torch.save({"model": build_sam2(cfg, None, device="cpu").state_dict()}, ckpt)
    snap = load_snapshot(_rewrite(snapshots["s_curve"], tmp_path / "one", keep={"cam0"}))
    views, _ = load_views(snap)
    plane = fit_table_plane(views, snap.up)
    seg = make_segmenter("sam2", snap, ckpt)
    masks = seg.segment(snap, views, plane)
    assert seg.name == "sam2" and seg._predictor is not None
    m = masks["cam0"]
    assert m.shape == views[0].depth.shape and m.dtype == bool
    h = np.nan_to_num(views[0].heights(plane.normal, plane.d), nan=0.0)
    assert not np.any(m & (h <= plane.noise))  # only pixels standing off the table


def test_snapshot_path_is_accepted(snapshots, tmp_path):
    d = tmp_path / "copy"
    shutil.copytree(snapshots["s_curve"], d)
    res = perceive(d, n_particles=30)
    assert res.particles.shape == (30, 3)
