"""run_over_demos: per-demo results and errors, in-process and through Ray local mode."""

from __future__ import annotations

from pathlib import Path

import pytest
from data_helpers import build_dataset

from core.data.driver import run_over_demos, summarize


def _stage():
    # a closure, so Ray/cloudpickle ships it by value to its workers
    def stage(demo):
        if demo.id == "d1":
            raise RuntimeError("bad demo")
        return {"id": demo.id, "frames": int(len(demo.poses())), "pid": __import__("os").getpid()}

    return stage


def test_in_process_collects_results_and_errors(tmp_path: Path) -> None:
    ds = build_dataset(tmp_path / "ds", wrist=False, playback=False)
    out = run_over_demos(ds, _stage(), workers=1, progress=False)
    assert list(out) == ["d0", "d1", "d2"]
    assert out["d0"].ok and out["d0"].result["frames"] == 8
    assert not out["d1"].ok and out["d1"].error == "RuntimeError: bad demo"
    assert "bad demo" in out["d1"].traceback
    assert out["d2"].ok
    assert summarize(out).startswith("2/3 demos ok")
    with pytest.raises(ValueError):
        run_over_demos(ds, _stage(), demo_ids=["../x"], workers=1, progress=False)


def test_ray_local_mode(tmp_path: Path) -> None:
    import os

    ds = build_dataset(
        tmp_path / "ds", demos=[(f"d{i}", "train") for i in range(4)], wrist=False, playback=False
    )
    out = run_over_demos(ds.path, _stage(), workers=2, progress=False)
    assert list(out) == ["d0", "d1", "d2", "d3"]
    assert [o.ok for o in out.values()] == [True, False, True, True]
    assert out["d1"].error == "RuntimeError: bad demo"
    assert {out[d].result["frames"] for d in ("d0", "d2", "d3")} == {8}
    pids = {out[d].result["pid"] for d in ("d0", "d2", "d3")}
    assert os.getpid() not in pids  # ran in Ray worker processes
    import ray

    assert not ray.is_initialized()  # the driver shut down the Ray it started
