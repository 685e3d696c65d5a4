"""Policy comparison behind the Compare panel, on a real (tiny, 2-step) particle run."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from app.server import compare
from app.server.service import InspectorService


@pytest.fixture(scope="module")
def with_run(template_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from core.policy.train import TrainOptions, build_config, train_from_source

    ds = tmp_path_factory.mktemp("compare") / "ds"
    shutil.copytree(template_dataset, ds)
    cfg = build_config("particles", tiny=True, image_size=None, backbone_weights=None)
    opts = TrainOptions(steps=2, device="cpu", eval_every=2, progress=False)
    train_from_source(ds, cfg, ds / "runs" / "tiny-particles", opts)
    return ds


def test_l1_end_of_chunk_by_hand() -> None:
    poses = np.zeros((5, 16))
    poses[:, 0] = np.arange(5)
    chunk = np.zeros((3, 16))
    chunk[-1, 0] = 2.5  # chunk from t=1 ends at action 3 = poses[4] (x = 4)
    assert compare.l1_end_of_chunk(chunk, poses, 1) == pytest.approx(1.5 / 16)
    # Past the end the target is the last pose (padding).
    assert compare.l1_end_of_chunk(chunk, poses, 4) == pytest.approx(1.5 / 16)


def test_series_and_rollout_on_a_real_run(with_run: Path) -> None:
    service = InspectorService(with_run)
    assert service.list_runs() == [
        {
            "name": "tiny-particles",
            "variant": "particles",
            "path": str(with_run / "runs" / "tiny-particles"),
        }
    ]
    demo = service.demo("demo_000")
    job = service.chunk_series("tiny-particles", "demo_000", None)
    assert job.wait(120) and job.state == "done", job.error
    s = job.result
    poses = demo.poses()
    assert s.variant == "particles" and s.chunks.shape == (len(poses), 20, 16)
    for t in (0, 7, len(poses) - 1):
        assert s.l1_end[t] == pytest.approx(compare.l1_end_of_chunk(s.chunks[t], poses, t))
    nums = s.numbers()
    assert nums["l1_k_initial_e3"] == pytest.approx(s.l1_end[0] * 1e3)
    assert nums["infer_ms_mean"] > 0
    # A run name that tries to leave the runs folder is refused.
    with pytest.raises(ValueError):
        service.load_run("../demos")


def test_rollout_of_the_humans_next_poses_lands_on_the_playback(template_dataset: Path) -> None:
    """The ghost of a chunk that is the human's own next k poses is the human's rope k frames
    later. From frame 2 (gripper open, rope at rest) the 20 poses close the gripper on the end
    (frame 6) and pull it 8 cm (frames 10-22), so the rope moves 8 cm where it is pulled.
    Not bit-equal: the ghost restarts from the particles alone (capsules rebuilt from them,
    no velocities), measured 1.1 mm apart at most; 3 mm allowed, far below the 8 cm travel."""
    service = InspectorService(template_dataset)
    demo, pb = service.demo("demo_000"), service.playback("demo_000")
    poses, t, k = demo.poses(), 2, 20
    ghost = compare.rollout(pb.particles[t], poses[t], poses[t + 1 : t + 1 + k], demo.rope_params())
    later = pb.particles[t + k]
    assert ghost.shape == later.shape
    assert np.linalg.norm(later - pb.particles[t], axis=1).max() > 0.07  # the chunk moves it
    gap = np.linalg.norm(ghost - later, axis=1)
    assert gap.max() < 0.003, f"ghost {1000 * gap.max():.1f} mm from the human's rope"


def test_partial_series_show_the_frames_computed_so_far(with_run: Path) -> None:
    """The Compare tab gets the series while it is computed: each partial holds exactly the
    final chunks for frames [0, done) and no chunk after them."""
    service = InspectorService(with_run)
    run, demo = service.load_run("tiny-particles"), service.demo("demo_000")
    partials: list[compare.ChunkSeries] = []
    full = compare.compute_series(
        run, "tiny-particles", demo, batch_size=3, on_partial=partials.append, partial_every_s=0
    )
    n = len(demo.poses())
    assert full.complete and full.done == n and full.chunk_at(n - 1) is not None
    assert [p.done for p in partials] == list(range(3, n, 3))
    for p in partials:
        assert not p.complete and p.chunks.shape == full.chunks.shape
        assert np.allclose(p.chunks[: p.done], full.chunks[: p.done], atol=1e-6)
        assert np.allclose(p.l1_end[: p.done], full.l1_end[: p.done], atol=1e-9)
        assert p.chunk_at(p.done - 1) is not None and p.chunk_at(p.done) is None
        assert p.numbers()["l1_k_mean_e3"] == pytest.approx(np.mean(p.l1_end[: p.done]) * 1e3)


def test_series_job_publishes_partials_to_listeners(with_run: Path) -> None:
    """A job's `partial` reaches its listeners as soon as it is set (the panels redraw)."""
    from app.server.jobs import JobRunner

    runner = JobRunner()
    seen: list[int] = []
    runner.add_listener(lambda j: seen.append(j.partial) if j.partial is not None else None)

    def work(progress) -> str:
        for i in range(1, 4):
            progress(i / 4, f"step {i}", partial=i)  # faster than the 0.1 s throttle
        return "done"

    job = runner.submit("demo", "k", work)
    assert job.wait(10) and job.result == "done"
    assert seen[:3] == [1, 2, 3] and job.partial == 3


def test_a_retrained_run_is_reloaded_and_its_series_recomputed(
    with_run: Path, tmp_path: Path
) -> None:
    from safetensors.numpy import load_file, save_file

    ds = tmp_path / "ds"
    shutil.copytree(with_run, ds)
    service = InspectorService(ds)
    first = service.chunk_series("tiny-particles", "demo_000", None)
    assert first.wait(120) and first.state == "done", first.error
    assert first.result.origin == "stored"  # training stored it with the run
    run_before = service.load_run("tiny-particles")
    again = service.chunk_series("tiny-particles", "demo_000", None)
    assert again.wait(60) and again.result is first.result  # cached in memory
    weights_file = ds / "runs" / "tiny-particles" / "model.safetensors"
    weights = load_file(weights_file)
    name = next(k for k in weights if "action_head" in k)
    weights[name] = weights[name] + 0.05
    save_file(weights, weights_file)  # retrained under the same name
    assert service.load_run("tiny-particles") is not run_before
    fresh = service.chunk_series("tiny-particles", "demo_000", None)
    assert fresh.wait(120) and fresh.state == "done"
    assert fresh.result.origin == "computed" and fresh.result is not first.result
    assert not np.allclose(fresh.result.chunks, first.result.chunks)
    other = InspectorService(ds)  # another server reads what this one stored
    mine = other.chunk_series("tiny-particles", "demo_000", None)
    assert mine.wait(120) and mine.state == "done" and mine.result.origin == "stored"
    np.testing.assert_array_equal(mine.result.chunks, fresh.result.chunks)


def test_train_sample_policies_reports_progress(
    compare_template: Path, tmp_path: Path, monkeypatch
) -> None:
    """What the Compare tab's "Train sample policies" button runs: both variants trained into
    runs/sample-*, listed by the service, progress reported per step (default steps: None)."""
    ds = tmp_path / "ds"
    shutil.copytree(compare_template, ds, ignore=shutil.ignore_patterns("runs"))
    monkeypatch.setattr(compare, "SAMPLE_STEPS", {"particles": 40, "vision": 4})
    monkeypatch.setattr(compare, "PROGRESS_POLL_S", 0.01)
    seen: list[tuple[float, str]] = []
    names = compare.train_sample_policies(ds, progress=lambda f, m="": seen.append((f, m)))
    assert names == ["sample-particles", "sample-vision"]
    runs = {r["name"]: r["variant"] for r in InspectorService(ds).list_runs()}
    assert runs == {"sample-particles": "particles", "sample-vision": "vision"}
    steps = [m for _, m in seen if "step" in m]
    assert any(m.startswith("particles: step") and m.endswith("/40") for m in steps), seen[-5:]
    assert all(0.0 <= f <= 1.0 for f, _ in seen)


def test_chunks_follow_the_runs_own_chunk_size(template_dataset: Path, tmp_path: Path) -> None:
    """A run trained with k=8: the service reports k=8, its series holds 8-action chunks whose
    L1 is taken against the human's 8th action, and the human chunk shown beside it has 8."""
    import dataclasses

    from core.policy.train import TrainOptions, build_config, train_from_source

    ds = tmp_path / "ds"
    shutil.copytree(template_dataset, ds)
    cfg = build_config("particles", tiny=True, image_size=None, backbone_weights=None)
    cfg = dataclasses.replace(cfg, chunk_size=8)
    opts = TrainOptions(steps=2, device="cpu", eval_every=2, progress=False)
    train_from_source(ds, cfg, ds / "runs" / "k8", opts)
    service = InspectorService(ds)
    assert service.run_chunk_size("k8") == 8
    job = service.chunk_series("k8", "demo_000", None)
    assert job.wait(120) and job.state == "done", job.error
    s = job.result
    poses = service.demo("demo_000").poses()
    assert s.chunk_size == 8 and s.chunks.shape == (len(poses), 8, 16)
    assert s.l1_end[3] == pytest.approx(
        float(np.mean(np.abs(s.chunks[3][-1] - poses[3 + 8])))  # action[t+7] = poses[t+8]
    )
    human = compare.human_chunk(poses, 3, s.chunk_size)
    assert human.shape == (8, 16) and np.array_equal(human, poses[4:12])
    assert np.array_equal(compare.human_chunk(poses, len(poses) - 2, 8)[1:], poses[[-1] * 7])
