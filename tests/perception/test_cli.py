"""`ropetwin perceive` and `ropetwin perceive-all` through the real Typer app."""

import json

import numpy as np
from typer.testing import CliRunner

from app.cli import app
from core.perception import PerceptionResult


def test_perceive_cli_writes_result(snapshots, tmp_path):
    out = tmp_path / "r.json"
    res = CliRunner().invoke(
        app, ["perceive", str(snapshots["loop"]), "--out", str(out), "--particles", "40"]
    )
    assert res.exit_code == 0, res.output
    assert "1 crossing" in res.output
    r = PerceptionResult.from_json(out)
    assert r.particles.shape == (40, 3)


def test_perceive_cli_bad_snapshot_exits_with_message(tmp_path):
    (tmp_path / "snap").mkdir()
    res = CliRunner().invoke(app, ["perceive", str(tmp_path / "snap"), "--out", "x.json"])
    assert res.exit_code == 1
    assert "cameras.json" in res.output


def test_perceive_all_over_a_dataset(snapshots, tmp_path):
    from core.data.rope_params import ROPE_PRESETS
    from core.data.store import Dataset
    from core.perception.derived import read_perception

    ds = Dataset.create(tmp_path / "ds", name="t", ropes={"rope_a": ROPE_PRESETS["rope_a"]})
    poses = np.zeros((3, 16))
    poses[:, [6, 14]] = 1.0  # identity quaternions (xyzw)
    for k in ("loop", "s_curve"):
        ds.add_demo(k, "rope_a", "test", "synthetic", poses, snapshot=snapshots[k])
    res = CliRunner().invoke(app, ["perceive-all", str(tmp_path / "ds"), "--workers", "1"])
    assert res.exit_code == 0, res.output
    assert "2/2 demos ok" in res.output
    for k, n in (("loop", 1), ("s_curve", 0)):
        demo = Dataset.open(tmp_path / "ds").demo(k)
        r = read_perception(demo)
        assert r is not None and len(r.crossings) == n
        prov = json.loads((demo.derived_dir / "provenance.json").read_text())
        assert prov["perception"]["params"]["n_particles"] == 100


def test_perceive_all_warns_of_a_rope_seen_shorter_than_the_catalogue_says(snapshots, tmp_path):
    """A demo's rope perceived 0.70 m long where its catalogue rope is 0.80 m (a piece not seen,
    as a tight knot's strands in contact make it) is flagged for review, and says why."""
    from core.data.rope_params import ROPE_PRESETS
    from core.data.store import Dataset
    from core.perception.derived import perception_summary, read_perception

    ds = Dataset.create(tmp_path / "ds", name="t", ropes={"rope_a": ROPE_PRESETS["rope_a"]})
    poses = np.zeros((3, 16))
    poses[:, [6, 14]] = 1.0
    for k in ("loop", "s_curve"):  # rendered 0.80 and 0.70 m long
        ds.add_demo(k, "rope_a", "test", "synthetic", poses, snapshot=snapshots[k])
    res = CliRunner().invoke(app, ["perceive-all", str(tmp_path / "ds"), "--workers", "1"])
    assert res.exit_code == 0, res.output
    ds = Dataset.open(tmp_path / "ds")
    short = perception_summary(ds.demo("s_curve"))
    assert read_perception(ds.demo("s_curve")).diagnostics.info["needs_review"]
    assert any(
        "the perceived rope is 0.70" in w and "the rope 0.800 m" in w for w in short.warnings
    )
    whole = perception_summary(ds.demo("loop"))
    assert not any("perceived rope is" in w for w in whole.warnings)
