"""The `ropetwin` console script: help works and start-up stays free of heavy imports."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("warp", "newton", "torch", "open3d", "viser", "ray")


def test_help_lists_subcommands() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "app", "--help"], capture_output=True, text=True, check=True
    ).stdout
    for name in ("version", "sim-demo"):
        assert name in out


def test_help_does_not_import_heavy_libraries() -> None:
    code = (
        "import sys\n"
        "from app.cli import app\n"
        "from typer.testing import CliRunner\n"
        "r = CliRunner().invoke(app, ['--help'])\n"
        "assert r.exit_code == 0, r.output\n"
        f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"imported at start-up: {out.stdout.strip()}"


def _cli(*args: str, timeout: int = 900) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, "-m", "app", *args], capture_output=True, text=True, timeout=timeout
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def test_version_names_each_library_with_its_installed_version() -> None:
    from importlib.metadata import PackageNotFoundError, version

    lines = _cli("version").stdout.splitlines()
    names = ["ropetwin", "newton", "warp-lang", "viser", "torch", "open3d"]
    assert [ln.split()[0] for ln in lines] == names
    for line, name in zip(lines, names, strict=True):
        try:
            want = version(name)
        except PackageNotFoundError:
            want = "(not installed)"
        assert line == f"{name} {want}"


def test_synth_then_process_through_the_cli(tmp_path) -> None:
    """`ropetwin synth` writes a small dataset (1 demo, tiny wrist streams), `ropetwin process`
    perceives it and plays it back: the perceived rope lies on the generator's true centreline
    and the playback covers every teleop frame."""
    import numpy as np

    from core.data.polyline import resample_polyline as resample
    from core.data.store import Dataset
    from core.perception.derived import read_perception
    from core.sim.derived import read_playback

    out = tmp_path / "ds"
    made = _cli("synth", str(out), "--demos", "1", "--wrist-size", "16x16", "-j", "1")
    assert "1 demos" in made.stdout and "1 generated now" in made.stdout
    ds = Dataset.open(out)
    (info,) = ds.list_demos()
    demo = ds.demo(info.id)
    poses = demo.poses()
    assert poses.shape == (info.n_frames, 16) and np.isfinite(poses).all()
    assert demo.wrist_frames("left").shape == (info.n_frames, 16, 16, 3)
    assert len(demo.snapshot().cameras) == 4 and read_perception(demo) is None
    truth = np.asarray(demo.ground_truth("centerline"))

    done = _cli("process", str(out))
    assert "1/1 demos ok" in done.stdout
    # warp's per-module load lines ("Module ... load on device 'cpu' took 0.7 ms") stay off
    assert "load on device" not in done.stdout + done.stderr
    again = Dataset.open(out).demo(info.id)
    res, pb = read_perception(again), read_playback(again)
    assert res is not None and pb is not None
    assert res.particles.shape == (100, 3) and pb.particles.shape == (info.n_frames, 100, 3)
    a, b = resample(res.particles, 300), resample(truth, 300)
    gap = np.linalg.norm(a[:, None] - b[None], axis=2)
    assert 0.5 * (gap.min(0).mean() + gap.min(1).mean()) < 0.005  # perceived on the truth
    assert np.linalg.norm(pb.particles[0] - res.particles, axis=1).mean() < 0.02
    assert np.isfinite(pb.particles).all()


def test_synth_refuses_an_unknown_world_bending_and_writes_nothing(tmp_path) -> None:
    out = tmp_path / "ds"
    proc = subprocess.run(
        [sys.executable, "-m", "app", "synth", str(out), "--world-bending", "stiff"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode != 0
    assert "--world-bending" in proc.stderr and "calibrated" in proc.stderr, proc.stderr
    assert not out.exists()
