"""`ropetwin policy-arrays` then `ropetwin train` on its NPZ: the path runs take to the GPU
machine (one file, no core.data needed there), end to end through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from app.cli import app as cli_app
from core.policy.dataset import load_npz


def test_policy_arrays_then_train_a_vision_run_on_the_npz(
    compare_template: Path, tmp_path: Path
) -> None:
    npz = tmp_path / "arrays.npz"
    r = CliRunner().invoke(
        cli_app, ["policy-arrays", str(compare_template), str(npz), "--cameras", "left,right"]
    )
    assert r.exit_code == 0, r.output
    assert "2 demos" in r.output
    demos = load_npz(npz)
    assert sorted(d.split for d in demos) == ["train", "val"]
    for d in demos:
        assert d.particles.shape == (d.n_frames, 100, 3)
        assert d.frames["left"].shape == (d.n_frames, 48, 64, 3)  # MP4s decoded on read

    out = tmp_path / "run"
    args = ["train", str(npz), "--out", str(out), "--variant", "vision", "--tiny"]
    args += ["--image-size", "48x64", "--steps", "2", "--eval-every", "2"]
    r = CliRunner().invoke(cli_app, args)
    assert r.exit_code == 0, r.output
    assert (out / "model.safetensors").is_file()
    assert json.loads((out / "config.json").read_text())["variant"] == "vision"


def test_policy_arrays_names_an_unprocessed_demo(compare_template: Path, tmp_path: Path) -> None:
    import shutil

    ds = tmp_path / "ds"
    shutil.copytree(compare_template, ds)
    (ds / "demos" / "demo_001" / "derived" / "playback.npz").unlink()
    r = CliRunner().invoke(cli_app, ["policy-arrays", str(ds), str(tmp_path / "a.npz")])
    assert r.exit_code != 0 and "demo_001" in r.output and "playback" in r.output
    r = CliRunner().invoke(
        cli_app, ["policy-arrays", str(ds), str(tmp_path / "b.npz"), "--skip-unprocessed"]
    )
    assert r.exit_code == 0, r.output
    assert "left out (no derived playback): demo_001" in r.output
    assert [d.demo_id for d in load_npz(tmp_path / "b.npz")] == ["demo_000"]
