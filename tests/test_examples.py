"""The self-contained examples still run and print what they promise (each in its own folder).

The others need a dataset, a trained run or a server (`app_*`, `policy_*`, `data_run_over_demos`)
and their code paths are tested where the capability is.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

CASES = {
    "annotate_apply_correction.py": (["--out", "{tmp}/annotate"], "saved revision 1: over strand"),
    "data_export.py": (["--out", "{tmp}/export"], "warnings"),
    "data_import_teleop.py": (["--out", "{tmp}/import"], "frames at 30 Hz"),
    "data_revisions.py": (["--out", "{tmp}/revisions"], "restored revision 1 as revision 3"),
    "perception_trace_mask.py": (["--out", "{tmp}/trace.png"], "points from"),
    "perception_snapshot.py": (["--out", "{tmp}/perception.png"], "crossing: over"),
    "sim_drag_rope.py": ([], "closest strands: 2."),
    "sim_batch_playback.py": (["--ropes", "2"], "rope-seconds per second"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_example_runs(name: str, tmp_path: Path) -> None:
    args, expect = CASES[name]
    cmd = [sys.executable, str(EXAMPLES / name), *(a.format(tmp=tmp_path) for a in args)]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert expect.lower() in r.stdout.lower(), r.stdout[-2000:]


def test_every_example_is_listed_or_needs_setup() -> None:
    """A new example is either run here or named as needing a dataset/run/server."""
    needs_setup = {
        "app_rest_correction.py",
        "app_serve.py",
        "data_run_over_demos.py",
        "fidelity_drift.py",
        "policy_predict_chunk.py",
        "policy_rollout.py",
        "policy_train_eval.py",
        "reliability_crash_check.py",
        "synth_generate.py",
        "synth_render_snapshot.py",
    }
    found = {p.name for p in EXAMPLES.glob("*.py")}
    assert found == set(CASES) | needs_setup
