"""Teleop import: CSV/NPZ parsing, 30 Hz resampling (linear + slerp), bad input, CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from data_helpers import ROPE
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from app.cli import app
from core.data.errors import DemoFormatError
from core.data.store import Dataset
from core.data.teleop import FIELDS, import_teleop, read_teleop, resample, sign_consistent

OMEGA = 1.3  # rad/s about z (left arm), about x (right arm)


def analytic(t: np.ndarray) -> np.ndarray:
    """A known bimanual trajectory: linear/sinusoidal positions, constant-rate rotations."""
    p = np.zeros((len(t), 16))
    p[:, 0] = 0.1 + 0.2 * t  # linear: exact under linear interpolation
    p[:, 1] = 0.05 * t
    p[:, 2] = 0.3
    p[:, 3:7] = Rotation.from_rotvec(np.outer(OMEGA * t, [0, 0, 1])).as_quat()
    p[:, 7] = np.clip(1.0 - 0.4 * t, 0, 1)
    p[:, 8] = -0.1
    p[:, 9] = 0.02 * t
    p[:, 10] = 0.1 + 0.01 * t
    p[:, 11:15] = Rotation.from_rotvec(np.outer(0.7 * t, [1, 0, 0])).as_quat()
    p[:, 15] = 0.5
    return p


def write_csv(path: Path, t: np.ndarray, poses: np.ndarray, time_col: str = "timestamp") -> Path:
    cols = [time_col] + [f"{arm}_{f}" for arm in ("left", "right") for f in FIELDS]
    rows = [",".join(cols)]
    for ti, p in zip(t, poses, strict=True):
        rows.append(",".join(repr(float(v)) for v in [ti, *p]))
    path.write_text("\n".join(rows) + "\n")
    return path


def test_csv_100hz_resampled_to_30hz_matches_analytic(tmp_path: Path) -> None:
    t = 5.0 + np.arange(0, 201) / 100.0  # 2 s at 100 Hz, starting at an arbitrary clock
    f = write_csv(tmp_path / "rec.csv", t, analytic(t - 5.0))
    t30, p30 = import_teleop(f)
    assert len(t30) == 61
    np.testing.assert_allclose(t30, np.arange(61) / 30, atol=1e-12)
    truth = analytic(t30)
    np.testing.assert_allclose(
        p30[:, [0, 1, 2, 7, 8, 9, 10, 15]], truth[:, [0, 1, 2, 7, 8, 9, 10, 15]], atol=1e-9
    )
    for sl in (slice(3, 7), slice(11, 15)):
        # slerp between samples of a constant-rate rotation reproduces it exactly
        err = (Rotation.from_quat(p30[:, sl]).inv() * Rotation.from_quat(truth[:, sl])).magnitude()
        assert err.max() < 1e-9
        np.testing.assert_allclose(np.linalg.norm(p30[:, sl], axis=1), 1.0, atol=1e-12)


def test_slerp_midpoint_not_linear() -> None:
    """Two samples 90 degrees apart: the midpoint is the 45-degree rotation (slerp), unit norm."""
    t = np.array([0.0, 1.0])
    p = np.zeros((2, 16))
    p[:, 6] = p[:, 14] = 1.0
    p[1, 3:7] = Rotation.from_euler("z", [[90]], degrees=True).as_quat()[0]
    tg, out = resample(t, p, fps=2.0)
    np.testing.assert_allclose(tg, [0.0, 0.5, 1.0])
    ang = Rotation.from_quat(out[1, 3:7]).as_euler("zyx", degrees=True)[0]
    assert ang == pytest.approx(45.0, abs=1e-9)
    np.testing.assert_allclose(out[:, 11:15], np.tile([0, 0, 0, 1.0], (3, 1)), atol=1e-12)


def test_sign_flipped_input_gives_sign_consistent_output(tmp_path: Path) -> None:
    t = np.arange(0, 101) / 100.0
    poses = analytic(t)
    poses[1::2, 3:7] *= -1  # same rotations, alternating quaternion signs
    poses[::3, 11:15] *= -1
    f = write_csv(tmp_path / "flip.csv", t, poses, time_col="t")
    _, out = import_teleop(f)
    for sl in (slice(3, 7), slice(11, 15)):
        dots = np.einsum("ij,ij->i", out[1:, sl], out[:-1, sl])
        assert np.all(dots > 0.99)  # neighbours on the same hemisphere, small steps
    truth = analytic(np.arange(len(out)) / 30)
    err = (Rotation.from_quat(out[:, 3:7]).inv() * Rotation.from_quat(truth[:, 3:7])).magnitude()
    assert err.max() < 1e-9  # a naive lerp of flipped signs would pass through ~0


def test_sign_consistent_helper() -> None:
    q = np.array([[0, 0, 0, 1.0], [0, 0, 0, -1.0], [0, 0, 0.1, -0.995]])
    out = sign_consistent(q)
    assert out[1, 3] == 1.0 and out[2, 3] > 0


def test_npz_variants_and_ms_timestamps(tmp_path: Path) -> None:
    t = np.arange(0, 31) / 60.0
    poses = analytic(t)
    np.savez(tmp_path / "a.npz", t=t, poses=poses)
    np.savez(tmp_path / "b.npz", t_ms=t * 1000, left=poses[:, :8], right=poses[:, 8:])
    cols = {
        f"{arm}_{f}": poses[:, i * 8 + j]
        for i, arm in enumerate(("left", "right"))
        for j, f in enumerate(FIELDS)
    }
    np.savez(tmp_path / "c.npz", time=t, **cols)
    outs = [import_teleop(tmp_path / n) for n in ("a.npz", "b.npz", "c.npz")]
    for tt, pp in outs[1:]:
        np.testing.assert_allclose(tt, outs[0][0], atol=1e-9)
        np.testing.assert_allclose(pp, outs[0][1], atol=1e-9)
    assert len(outs[0][0]) == 16


def _rec(tmp_path: Path, n: int = 20) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) / 100.0
    return t, analytic(t)


def test_missing_column(tmp_path: Path) -> None:
    t, p = _rec(tmp_path)
    f = write_csv(tmp_path / "m.csv", t, p)
    lines = f.read_text().splitlines()
    header = lines[0].split(",")
    idx = header.index("right_qw")
    f.write_text(
        "\n".join(",".join(c for j, c in enumerate(line.split(",")) if j != idx) for line in lines)
    )
    with pytest.raises(DemoFormatError, match="missing columns: right_qw") as err:
        read_teleop(f)
    assert err.value.file == str(f)
    g = tmp_path / "notime.csv"
    g.write_text("\n".join(lines).replace("timestamp", "clock"))
    with pytest.raises(DemoFormatError, match="missing timestamp column"):
        read_teleop(g)


def test_nan_backwards_duplicate_and_garbage(tmp_path: Path) -> None:
    t, p = _rec(tmp_path)
    p_nan = p.copy()
    p_nan[7, 2] = np.nan
    with pytest.raises(DemoFormatError, match="NaN/inf at rows 7") as err:
        read_teleop(write_csv(tmp_path / "nan.csv", t, p_nan))
    assert err.value.file.endswith("nan.csv")
    tb = t.copy()
    tb[5] = tb[3]
    with pytest.raises(DemoFormatError, match="backwards at rows 5"):
        read_teleop(write_csv(tmp_path / "back.csv", tb, p))
    td = t.copy()
    td[9] = td[8]
    with pytest.raises(DemoFormatError, match="duplicated timestamps at rows 9"):
        read_teleop(write_csv(tmp_path / "dup.csv", td, p))
    f = write_csv(tmp_path / "txt.csv", t, p)
    f.write_text(f.read_text().replace(repr(float(p[3, 0])), "oops", 1))
    with pytest.raises(DemoFormatError, match="not a number"):
        read_teleop(f)
    with pytest.raises(DemoFormatError, match="unsupported teleop format"):
        read_teleop(tmp_path / "x.json")
    with pytest.raises(DemoFormatError, match="missing file"):
        read_teleop(tmp_path / "absent.csv")
    p_open = p.copy()
    p_open[:, 7] = 50.0
    with pytest.raises(DemoFormatError, match="openness"):
        read_teleop(write_csv(tmp_path / "open.csv", t, p_open))


def test_cli_import_teleop_and_snapshot(tmp_path: Path) -> None:
    from data_helpers import write_snapshot_dir

    ds = Dataset.create(tmp_path / "ds", "tiny", {"rope_a": ROPE})
    t = np.arange(0, 101) / 100.0
    f = write_csv(tmp_path / "rec.csv", t, analytic(t))
    runner = CliRunner()
    r = runner.invoke(
        app, ["import-teleop", str(f), "--dataset", str(ds.path), "--demo", "r1", "--split", "val"]
    )
    assert r.exit_code == 0, r.output
    d = ds.demo("r1")
    assert d.meta.split == "val" and d.meta.n_frames == 31 and d.meta.source == "teleop-import"
    assert (d.path / "teleop_raw.csv").read_bytes() == f.read_bytes()
    snap = write_snapshot_dir(tmp_path / "cap")
    r = runner.invoke(
        app, ["import-snapshot", str(snap), "--dataset", str(ds.path), "--demo", "r1"]
    )
    assert r.exit_code == 0, r.output
    assert d.snapshot().camera_names == ["cam0", "cam1"]
    # errors: exit code 1, message names the file, nothing written
    bad = write_csv(tmp_path / "bad.csv", t[::-1].copy(), analytic(t))
    r = runner.invoke(app, ["import-teleop", str(bad), "--dataset", str(ds.path), "--demo", "r2"])
    assert r.exit_code == 1 and "bad.csv" in r.output and "backwards" in r.output
    assert "r2" not in ds
    (snap / "cam1" / "rgb.png").unlink()
    r = runner.invoke(
        app, ["import-snapshot", str(snap), "--dataset", str(ds.path), "--demo", "r3"]
    )
    assert r.exit_code == 1 and "rgb.png" in r.output
    assert "r3" not in ds and sorted(p.name for p in ds.demos_dir.iterdir()) == ["r1"]
    # an unsafe demo id is refused before anything (not even the dataset) is created
    r = runner.invoke(
        app, ["import-teleop", str(f), "--dataset", str(tmp_path / "new"), "--demo", "../x"]
    )
    assert r.exit_code == 1 and "invalid demo id" in r.output
    assert not (tmp_path / "new").exists() and not (tmp_path / "x").exists()
