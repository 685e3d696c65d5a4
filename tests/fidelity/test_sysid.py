"""System identification on a constructed world (tests/fidelity/sysid_world.py): a small-budget
fit halves the drift on a demo outside the fit, stores an append-only version with its report,
and the pipeline plays back with it; bad input is a clear error and changes nothing."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from sysid_world import NOMINAL, WORLD, build_world_dataset
from typer.testing import CliRunner

from app.cli import app
from core.data.rope_versions import RopeVersionError
from core.data.store import Dataset
from core.fidelity.rope_fit import fit_rope
from core.fidelity.sysid import FitConfig, FitError

CFG = FitConfig(budget=25, popsize=4, keys=("bend_stiffness", "friction"), sigma0=0.8, seed=3)


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    return build_world_dataset(tmp_path_factory.mktemp("sysid") / "world").path


@pytest.fixture
def ds(template: Path, tmp_path: Path) -> Dataset:
    shutil.copytree(template, tmp_path / "ds")
    return Dataset.open(tmp_path / "ds")


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


def test_a_small_fit_halves_the_drift_outside_the_fit(ds: Dataset) -> None:
    from core.pipeline import playback_is_current, rebuild_playback

    out = fit_rope(ds, "rope_t", cfg=CFG)
    rep = out.report
    assert rep["fit_demos"] == ["fit_0", "fit_1"] and rep["held_out_demos"] == ["held_0"]
    assert rep["objective_after"] < 0.5 * rep["objective_before"]
    held = rep["held_out"]["held_0"]
    nominal, fitted = held["nominal"]["truth_mean_m"], held["fitted"]["truth_mean_m"]
    assert nominal > 3e-3, nominal  # the world differs clearly from the nominal twin
    assert fitted <= 0.5 * nominal, (nominal, fitted, rep["params_after"])
    # fitted parameters move towards the world's
    after = rep["params_after"]
    assert after["bend_stiffness"] > 2 * NOMINAL.bend_stiffness
    assert abs(np.log(after["friction"] / WORLD.friction)) < abs(
        np.log(NOMINAL.friction / WORLD.friction)
    )
    # PhysTwin's three scores on the held-out demo, and the re-grounded twin beside them
    for key in ("chamfer_m", "tracking_m"):
        assert held["fitted"][key] is not None
    assert held["reground"]["snapshot_mean_m"] < held["fitted"]["snapshot_mean_m"]
    # a new current version, the nominal kept, the report (JSON + PNG) beside it
    back = Dataset.open(ds.path)
    assert out.version == 1 and back.rope_version("rope_t") == 1
    assert back.rope_params("rope_t", 0) == NOMINAL
    assert back.rope_params("rope_t").bend_stiffness == pytest.approx(after["bend_stiffness"])
    assert out.report_path.exists() and out.report_path.with_suffix(".png").stat().st_size > 5000
    assert json.loads(out.report_path.read_text())["version"] == 1
    # playback uses the current version and records it; another version makes it stale
    demo = back.demo("held_0")
    pb = rebuild_playback(demo)
    assert demo.provenance()["playback"]["params"]["rope_version"] == 1
    assert playback_is_current(demo)
    truth = demo.ground_truth("world_particles")
    assert np.linalg.norm(pb.particles - truth, axis=-1).mean() <= 0.5 * nominal + 1e-3
    back.set_rope_version("rope_t", 0)
    assert not playback_is_current(back.demo("held_0"))
    assert playback_is_current(back.demo("held_0"), rope_version=1)


def test_bad_input_is_a_clear_error_and_changes_nothing(ds: Dataset) -> None:
    before = _files(ds.path)
    with pytest.raises(KeyError, match="unknown rope id 'rope_z'"):
        fit_rope(ds, "rope_z", cfg=CFG)
    with pytest.raises(FitError, match=r"none of the demos \[.plain.\] has observations to fit to"):
        fit_rope(ds, "rope_u", cfg=CFG)
    with pytest.raises(FitError, match="demo of another rope"):
        fit_rope(ds, "rope_t", ["plain"], cfg=CFG)
    assert _files(ds.path) == before
    ds.set_rope("rope_t", NOMINAL.with_(friction=5.0))
    before = _files(ds.path)
    with pytest.raises(RopeVersionError, match=r"friction = 5 outside"):
        fit_rope(ds, "rope_t", cfg=CFG)
    assert _files(ds.path) == before
    res = CliRunner().invoke(app, ["fit-rope", str(ds.path), "--rope", "rope_z"])
    assert res.exit_code == 1 and "unknown rope id 'rope_z'" in res.output
    res = CliRunner().invoke(app, ["fit-rope", str(ds.path), "--rope", "rope_u"])
    assert res.exit_code == 1 and "has observations to fit to" in res.output
    assert _files(ds.path) == before


def _perceive_in_part(ds: Dataset, demo_id: str) -> None:
    """Make the demo's perceived start half of the rope (as a tight knot's strands in contact
    make it): 30 particles along its first half."""
    from sysid_world import _result

    from core.data.polyline import resample_polyline
    from core.perception.derived import initial_particles

    demo = ds.demo(demo_id)
    half = initial_particles(demo)[: len(initial_particles(demo)) // 2]
    _result(resample_polyline(half, NOMINAL.n_particles)).to_json(
        demo.derived_dir / "perception.json"
    )


def test_a_demo_whose_start_is_perceived_in_part_is_not_fitted_on(ds: Dataset) -> None:
    """The fit leaves out a demo whose start is half the rope and says why (report and command
    line); a held-out one is scored and named; with no whole start left the fit is an error
    that names them and changes nothing."""
    _perceive_in_part(ds, "fit_1")
    _perceive_in_part(ds, "held_0")
    cfg = FitConfig(budget=5, popsize=4, keys=("friction",), sigma0=0.3, seed=2)
    rep = fit_rope(ds, "rope_t", cfg=cfg, save=False).report
    assert rep["fit_demos"] == ["fit_0"]
    assert list(rep["skipped_demos"]) == ["fit_1"]
    assert "the start is 0.386 m long, the rope 0.800 m" in rep["skipped_demos"]["fit_1"]
    assert "fix its skeleton" in rep["skipped_demos"]["fit_1"]
    assert list(rep["held_out_partial_starts"]) == ["held_0"]
    assert rep["held_out"]["held_0"]["fitted"] is not None
    res = CliRunner().invoke(
        app,
        ["fit-rope", str(ds.path), "--rope", "rope_t", "--budget", "5", "--popsize", "4"]
        + ["--dry-run"],
    )
    assert res.exit_code == 0, res.output
    assert "not fitted on fit_1: the start is 0.386 m long" in res.output
    assert "perceived in part: held_0" in res.output
    _perceive_in_part(ds, "fit_0")
    before = _files(ds.path)
    with pytest.raises(FitError, match=r"no demo to fit rope 'rope_t' starts from the whole rope"):
        fit_rope(ds, "rope_t", cfg=cfg)
    assert _files(ds.path) == before


def test_the_inspector_fit_job_names_the_demos_it_left_out(ds: Dataset) -> None:
    """The Rope tab's fit job (the server's) reports a demo left out for its partial start, and
    the tab's status says so."""
    from app.server.service import InspectorService
    from app.ui.panels.rope import fit_done_markdown

    _perceive_in_part(ds, "fit_1")
    job = InspectorService(ds.path).fit_rope_job("rope_t", budget=5, popsize=4)
    assert job.wait(600) and job.state == "done", job.error
    assert list(job.result["skipped_demos"]) == ["fit_1"]
    text = fit_done_markdown(job.result)
    assert "fitted: version **1** current" in text
    assert "not fitted on **fit_1**: the start is 0.386 m long" in text


def test_rope_versions_cli_lists_and_switches(ds: Dataset) -> None:
    ds.add_rope_version("rope_t", NOMINAL.with_(friction=0.3), source="manual")
    res = CliRunner().invoke(app, ["rope-versions", str(ds.path), "--rope", "rope_t"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0].startswith("  rope_t v0 nominal") and lines[1].startswith("* rope_t v1 manual")
    res = CliRunner().invoke(app, ["rope-versions", str(ds.path), "--rope", "rope_t", "--set", "0"])
    assert res.exit_code == 0 and res.output.startswith("* rope_t v0")
    res = CliRunner().invoke(app, ["rope-versions", str(ds.path), "--rope", "rope_t", "--set", "4"])
    assert res.exit_code == 1 and "has no version 4" in res.output
    assert Dataset.open(ds.path).rope_version("rope_t") == 0


def test_a_regrounded_playback_is_what_policies_train_on(ds: Dataset, tmp_path: Path) -> None:
    from core.export.exporter import export_dataset
    from core.pipeline import process_demo
    from core.sim.derived import read_playback

    res = CliRunner().invoke(app, ["process", str(ds.path), "--demo", "held_0", "--reground"])
    assert res.exit_code == 0, res.output
    demo = ds.demo("held_0")
    params = demo.provenance()["playback"]["params"]
    assert params["reground"] == [15, 30, 44] and params["rope_version"] == 0
    pb = read_playback(demo)
    truth = demo.ground_truth("world_particles")
    for f in (15, 30, 44):  # re-seeded at the (here exact) perceived rope, then settled
        assert np.linalg.norm(pb.particles[f] - truth[f], axis=1).mean() < 3e-3
    assert pb.grasped[15:, 0].all()  # the drag's grasp is kept through every re-seed
    assert not process_demo(demo, reground=True, with_drift=False).played_back  # current
    out = export_dataset(ds, tmp_path / "npz", "npz", progress=False)
    with np.load(tmp_path / "npz" / "episodes" / "held_0.npz") as z:
        np.testing.assert_array_equal(z["particles"], pb.particles)
    assert [e["id"] for e in out.episodes] == ["held_0"]
    # a plain `process` replays without re-grounding (the re-grounded one is stale for it)
    assert process_demo(demo, with_drift=False).played_back
    assert demo.provenance()["playback"]["params"]["reground"] is False
    res = CliRunner().invoke(app, ["process", str(ds.path), "--rope-version", "3"])
    assert res.exit_code == 1 and "has no version 3" in res.output


def test_a_candidate_the_twin_loses_scores_worst_and_the_search_goes_on(
    ds: Dataset, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A rope that leaves finite numbers (SimulationDiverged from batch_playback) must not end
    a fit: that candidate scores DIVERGED_SCORE, the others keep their real scores. The twin
    on main does not diverge on this world's drag for any parameters (tried up to EI 1e30), so
    the loss is injected where it arises: batch_playback raises for worlds over a friction."""
    import core.sim.playback as pb
    from core.fidelity.rope_fit import prepare
    from core.fidelity.sysid import DIVERGED_SCORE, evaluate, search

    real = pb.batch_playback

    def losing(starts, poses, plist, **kw):
        lost = [k for k, p in enumerate(plist) if p.friction > 0.61]
        if lost:
            raise pb.SimulationDiverged(3, lost)
        return real(starts, poses, plist, **kw)

    monkeypatch.setattr(pb, "batch_playback", losing)
    demos = prepare(ds, ["fit_0"], "fit")
    cfg = FitConfig(budget=9, popsize=4, keys=("friction", "damping"), sigma0=1.0, seed=2)
    lost = NOMINAL.with_(friction=1.5)
    fs, drifts = evaluate(demos, [NOMINAL, lost, NOMINAL.with_(friction=0.3)], cfg)
    alone, _ = evaluate(demos, [NOMINAL], cfg)
    assert fs[1] == DIVERGED_SCORE and drifts[1] is None
    assert fs[0] == pytest.approx(alone[0]) and fs[0] < DIVERGED_SCORE and drifts[0] is not None
    assert fs[2] < DIVERGED_SCORE
    trace = search(demos, NOMINAL, cfg)
    assert trace.evaluations == 9 and trace.diverged  # about half the candidates go past 0.61
    assert all(d["friction"] > 0.61 for d in trace.diverged)
    assert trace.best["friction"] <= 0.61 and trace.best_f < DIVERGED_SCORE
    with pytest.raises(FitError, match="diverges with the starting parameters on every"):
        search(demos, lost, cfg)


def test_demos_the_start_loses_are_left_out_of_the_fit_and_the_scores(
    ds: Dataset, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A demo whose start the twin launches (as perception's start of one paper-preset demo
    did, tests/sim/test_playback.py) is dropped from the fit and named; a held-out variant
    the twin loses is None, counted in the summary, and the other scores stand."""
    import core.sim.playback as pb
    from core.fidelity.rope_fit import evaluate_held_out, prepare, summarize
    from core.fidelity.sysid import search

    demos = prepare(ds, ["fit_0", "fit_1"], "fit")
    real = pb.batch_playback

    def losing(starts, poses, plist, **kw):
        lost = [
            k
            for k, (q, p) in enumerate(zip(poses, plist, strict=True))
            if np.array_equal(q, demos[1].poses) or p.friction > 0.61
        ]
        if lost:
            raise pb.SimulationDiverged(0, lost)
        return real(starts, poses, plist, **kw)

    monkeypatch.setattr(pb, "batch_playback", losing)
    cfg = FitConfig(budget=5, popsize=4, keys=("friction", "damping"), sigma0=0.3, seed=2)
    trace = search(demos, NOMINAL, cfg)
    assert trace.dropped == ["fit_1"] and np.isfinite(trace.start_f) and trace.evaluations == 5
    held = prepare(ds, ["held_0", "fit_1"], "eval")
    evals = evaluate_held_out(held, NOMINAL, NOMINAL.with_(friction=1.5), cfg)
    assert evals["held_0"]["nominal"]["truth_mean_m"] is not None
    assert evals["fit_1"]["nominal"] is None and evals["held_0"]["fitted"] is None
    summary = summarize(evals)
    assert summary["nominal"]["demos"] == 1 and summary["nominal"]["diverged"] == 1
    assert summary["fitted"]["demos"] == 0 and summary["fitted"]["diverged"] == 2


def test_nudged_starts_copy_each_demo_with_its_start_moved_in_the_table_plane():
    from core.fidelity.sysid import FitConfig, FitDemo, FitError, with_nudged_starts

    start = np.stack([np.linspace(0, 0.5, 20), np.zeros(20), np.full(20, 0.005)], axis=1)
    demos = [FitDemo(f"d{i}", start + i, np.zeros((3, 16)), object()) for i in range(2)]
    out = with_nudged_starts(demos, FitConfig(start_repeats=3, start_nudge=2e-4))
    assert [d.demo_id for d in out] == ["d0", "d1"] * 3
    assert out[0] is demos[0] and out[1] is demos[1]
    for copy, orig in zip(out[2:], demos * 2, strict=True):
        moved = copy.start - orig.start
        np.testing.assert_allclose(np.linalg.norm(moved[:, :2], axis=1), 2e-4)
        assert not moved[:, 2].any() and copy.obs is orig.obs
    assert not np.array_equal(out[2].start, out[4].start)  # each copy its own nudge
    assert with_nudged_starts(demos, FitConfig()) == demos
    with pytest.raises(FitError, match="start_repeats"):
        FitConfig(start_repeats=0)
