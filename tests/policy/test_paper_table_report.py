"""benchmarks/paper_table_report.py: pooled mean ± std over seeds x demos, paired tests over
test demos (seed-averaged), closed-loop rates, plots, from the files the GPU batch returns."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import paper_table_report as report  # noqa: E402

DEMOS = [f"t{i}" for i in range(6)]


def _timing(mode: str, ms: float, sd: float, mb: float) -> dict:
    return {"mode": mode, "dtype": "float32", "mean_ms": ms, "std_ms": sd, "peak_mb": mb}


def _metrics(tmp_path: Path) -> tuple[Path, dict]:
    rng = np.random.default_rng(0)
    runs, l1 = {}, {}
    rows = []
    for v, base in (("particles", 20.0), ("rgbd", 30.0)):
        for seed in (0, 1):
            per_demo = base + rng.normal(0, 5, len(DEMOS))
            l1[(v, seed)] = per_demo
            per_step = [list(np.linspace(0.5, 1.0, 4) * x) for x in per_demo]
            cl = None
            if v == "particles":
                cl = {
                    "per_demo": [
                        {"knot_undone": i % 3 == 0, "final_distance_to_human_mm": 10.0 + i}
                        for i in range(len(DEMOS))
                    ]
                }
            else:
                cl = {"skipped": "ModuleNotFoundError: No module named 'open3d'"}
            runs[f"run_{v}_s{seed}"] = {
                "variant": v,
                "seed": seed,
                "test": {
                    "demo_ids": DEMOS,
                    "l1_end_of_chunk_per_demo_1e-3": list(per_demo),
                    "l1_per_step_per_demo_1e-3": per_step,
                },
                "closed_loop": cl,
            }
            for d, ps in zip(DEMOS, per_step, strict=True):
                rows += [[v, seed, d, k + 1, x] for k, x in enumerate(ps)]
    metrics = {
        "card": "NVIDIA H100 80GB HBM3",
        "torch": "2.11",
        "data": {"file": "paper.npz", "n_demos": 6, "split": "test"},
        "train": {"budget_s": 540.0},
        "runs": runs,
        "closed_loop_human": {
            "per_demo": [],
            "knot_undone_rate": 0.5,
            "final_distance_to_human_mm": {"mean": 0.01, "std": 0.0},
            "n_demos": 6,
        },
        "timing": {
            "particles": [
                _timing("eager", 5.0, 0.1, 250.0),
                _timing("graph", 1.2, 0.01, 281.0),
            ],
            "rgbd": [{"mode": "graph", "dtype": "float32", "error": "RuntimeError()"}],
        },
        "original_act": {
            "timings": [
                {"ms_mean": 10.6, "ms_std": 0.3, "peak_mb_above_weights": 80.0, "weights_mb": 339.0}
            ]
        },
    }
    (tmp_path / "metrics.json").write_text(json.dumps(metrics))
    with (tmp_path / "l1_curves.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["variant", "seed", "demo", "step", "l1_1e-3"])
        w.writerows(rows)
    return tmp_path, l1


def test_table_numbers_and_paired_tests(tmp_path):
    folder, l1 = _metrics(tmp_path)
    report.main([str(folder), "--out", str(tmp_path / "r")])
    rep = json.loads((tmp_path / "r" / "report.json").read_text())
    pooled = np.concatenate([l1[("particles", 0)], l1[("particles", 1)]])
    assert rep["l1"]["particles"]["mean"] == pytest.approx(pooled.mean())
    assert rep["l1"]["particles"]["std"] == pytest.approx(pooled.std())
    seed_means = [l1[("particles", s)].mean() for s in (0, 1)]
    assert rep["l1"]["particles"]["seed_spread"] == pytest.approx(np.std(seed_means))
    # paired over demos, each demo averaged over the seeds
    a = (l1[("particles", 0)] + l1[("particles", 1)]) / 2
    b = (l1[("rgbd", 0)] + l1[("rgbd", 1)]) / 2
    (pair,) = rep["paired"]
    assert (pair["a"], pair["b"], pair["n_demos"]) == ("particles", "rgbd", 6)
    assert pair["wilcoxon_p"] == pytest.approx(stats.wilcoxon(a, b).pvalue)
    assert pair["ttest_rel_p"] == pytest.approx(stats.ttest_rel(a, b).pvalue)
    assert pair["mean_diff_1e-3"] == pytest.approx((a - b).mean())
    cl = rep["closed_loop"]
    assert cl["particles"]["knot_undone_rate"] == pytest.approx(4 / 12)
    assert cl["particles"]["final_distance_mm"]["mean"] == pytest.approx(12.5)
    assert "open3d" in cl["rgbd"]["skipped"]
    assert rep["timing"]["particles"]["mode"] == "graph" and rep["timing"]["rgbd"] is None
    table = (tmp_path / "r" / "table.md").read_text()
    assert "| particles | 2 |" in table and "9.70 ± 7.95" in table
    assert "33%" in table and "closed loop not run for rgbd" in table
    assert "original ACT" in table and "10.600 ± 0.300" in table
    assert (tmp_path / "r" / "l1_per_step.png").stat().st_size > 1000
