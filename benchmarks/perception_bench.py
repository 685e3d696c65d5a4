"""Perception accuracy and latency on the synthetic test split (generator ground truth).

Reports, per snapshot and in total: centerline error (symmetric mean distance between the
particle polyline and the true centerline, mm), ordering (particles follow the true arc length
monotonically, either direction), crossings (over/under right per true crossing, missed, false)
and warm latency per stage. Run:

    .venv/bin/python benchmarks/perception_bench.py --dataset sessions/paper --split test
    .venv/bin/python benchmarks/perception_bench.py --own 17      # no dataset: render our own

`--own N` renders N snapshots of core.synth knot layouts of the test rope (rope_d) with
core.synth.render (4 views, 640x480, depth noise), used when no generated dataset exists.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_machine import describe

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def sym_mean_dist(a: np.ndarray, b: np.ndarray, n: int = 500) -> float:
    """Symmetric mean distance between two polylines, both densely resampled (metres)."""
    from scipy.spatial import cKDTree

    from core.data.polyline import resample_polyline as resample

    A, B = resample(a, n), resample(b, n)
    da, _ = cKDTree(B).query(A)
    db, _ = cKDTree(A).query(B)
    return 0.5 * (float(da.mean()) + float(db.mean()))


def true_fractions(particles: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Arc-length fraction along the true centerline of each particle's nearest point."""
    from core.data.polyline import resample_polyline as resample
    from core.perception.skeleton import point_fraction

    dense = resample(truth, 2000)
    return np.array([point_fraction(dense, p) for p in particles])


def monotonic(s: np.ndarray, tol: float = 0.005) -> bool:
    d = np.diff(s)
    return bool(np.all(d > -tol) or np.all(d < tol))


def match_crossings(found, true, reversed_: bool, tol: float = 0.05):
    """(right, wrong, missed, false): over/under per true crossing, and unmatched found ones."""
    used = set()
    right = wrong = missed = 0
    for t in true:
        so, su = t["s_over"], t["s_under"]
        if reversed_:
            so, su = 1 - so, 1 - su
        best, best_d, best_ok = None, tol, False
        for k, c in enumerate(found):
            if k in used:
                continue
            d_same = max(abs(c.s_over - so), abs(c.s_under - su))
            d_swap = max(abs(c.s_over - su), abs(c.s_under - so))
            if min(d_same, d_swap) < best_d:
                best, best_d, best_ok = k, min(d_same, d_swap), d_same <= d_swap
        if best is None:
            missed += 1
        else:
            used.add(best)
            right += best_ok
            wrong += not best_ok
    return right, wrong, missed, len(found) - len(used)


def own_snapshots(n: int, out: Path) -> list[dict]:
    """Render n snapshots of random knot layouts of the test rope (rope_d) with core.synth."""
    from core.data.rope_params import ROPE_PRESETS
    from core.synth.knots import KNOT_TYPES, make_layout
    from core.synth.render import default_wrist_cameras, render_snapshot

    rope = ROPE_PRESETS["rope_d"]
    items = []
    for i in range(n):
        rng = np.random.default_rng(1000 + i)
        kind = KNOT_TYPES[i % len(KNOT_TYPES)]
        lay = make_layout(kind, rope.length, rope.radius, rng)
        cams = default_wrist_cameras(
            4, 640, 480, center=(*lay.centerline[:, :2].mean(0), 0.0), rng=rng, jitter=0.01
        )
        d = render_snapshot(
            out / f"own_{i:03d}", lay.centerline, lay.radius, rope.colour, cams, rng=rng
        )
        items.append(
            {
                "id": f"own_{i:03d}",
                "kind": kind,
                "snapshot": d,
                "centerline": lay.centerline,
                "crossings": [c.to_dict() for c in lay.crossings],
            }
        )
    return items


def dataset_snapshots(path: Path, split: str) -> list[dict]:
    from core.data.store import Dataset

    ds = Dataset.open(path)
    items = []
    for info in ds.list_demos():
        if split != "all" and info.split != split:
            continue
        demo = ds.demo(info.id)
        gt = demo.path / "ground_truth"
        items.append(
            {
                "id": info.id,
                "kind": json.loads((demo.path / "meta.json").read_text()).get("knot", "?"),
                "snapshot": demo.snapshot_dir,
                "centerline": np.load(gt / "centerline.npy").astype(np.float64),
                "crossings": json.loads((gt / "crossings.json").read_text()),
            }
        )
    return items


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataset", type=Path, default=ROOT / "sessions" / "paper")
    ap.add_argument("--split", default="test")
    ap.add_argument("--own", type=int, default=0, help="render N own snapshots instead")
    ap.add_argument("--segmenter", default="plane")
    ap.add_argument("--only", default="", help="comma list of demo ids to run (default: all)")
    ap.add_argument("--repeats", type=int, default=3, help="warm timing runs per snapshot")
    ap.add_argument(
        "--cpu-stages", action="store_true", help="per-stage times in process CPU time, not wall"
    )
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "perception.json")
    args = ap.parse_args()

    from core.perception import PerceptionError, load_snapshot, perceive

    if args.cpu_stages:
        import core.perception.pipeline as pipeline

        pipeline.STAGE_CLOCK = time.process_time

    tmp = None
    if args.own or not (args.dataset / "dataset.json").exists():
        n = args.own or 17
        tmp = tempfile.TemporaryDirectory(prefix="ropetwin-percbench-")
        print(f"rendering {n} own snapshots (core.synth knots + render, rope_d)...", flush=True)
        items = own_snapshots(n, Path(tmp.name))
        source = f"own: {n} core.synth layouts of rope_d rendered by core.synth.render"
    else:
        items = dataset_snapshots(args.dataset, args.split)
        if args.only:
            keep = set(args.only.split(","))
            items = [it for it in items if it["id"] in keep]
        source = f"{args.dataset.name} dataset, split {args.split} ({len(items)} snapshots)"
    if not items:
        raise SystemExit(f"no snapshots in {args.dataset} split {args.split}")
    print(source, flush=True)

    snaps = [load_snapshot(it["snapshot"]) for it in items]
    perceive(snaps[0], segmenter=args.segmenter)  # warm-up: imports, caches
    rows, stage_ms = [], {}
    totals, cpus = [], []
    for it, snap in zip(items, snaps, strict=True):
        row = {"id": it["id"], "kind": it["kind"], "true_crossings": len(it["crossings"])}
        try:
            runs, cpu = [], []
            for _ in range(args.repeats):
                c0 = time.process_time()
                runs.append(perceive(snap, segmenter=args.segmenter))
                cpu.append(1000.0 * (time.process_time() - c0))
        except PerceptionError as exc:
            row.update(error=str(exc))
            rows.append(row)
            print(f"{it['id']}: ERROR {exc}", flush=True)
            continue
        res = runs[-1]
        t = [r.diagnostics.timings_ms["total"] for r in runs]
        totals.append(statistics.median(t))
        cpus.append(statistics.median(cpu))
        for r in runs:
            for k, v in r.diagnostics.timings_ms.items():
                stage_ms.setdefault(k, []).append(v)
        gt = it["centerline"]
        err = sym_mean_dist(res.particles, gt)
        s = true_fractions(res.particles, gt)
        reversed_ = bool(s[-1] < s[0])
        right, wrong, missed, false = match_crossings(res.crossings, it["crossings"], reversed_)
        row.update(
            err_mm=1000 * err,
            monotonic=monotonic(s),
            right=right,
            wrong=wrong,
            missed=missed,
            false=false,
            ms=statistics.median(t),
            warnings=res.diagnostics.warnings,
        )
        rows.append(row)
        print(
            f"{it['id']} {it['kind']:>12}: err {1000 * err:5.2f} mm  mono {row['monotonic']}  "
            f"x right {right} wrong {wrong} missed {missed} false {false}  "
            f"{row['ms']:.0f} ms",
            flush=True,
        )

    ok = [r for r in rows if "err_mm" in r]
    n_true = sum(r["true_crossings"] for r in rows)
    summary = {
        "source": source,
        "segmenter": args.segmenter,
        "machine": describe(),
        "snapshots": len(rows),
        "failed": len(rows) - len(ok),
        "centerline_err_mm_mean": float(np.mean([r["err_mm"] for r in ok])) if ok else None,
        "centerline_err_mm_median": float(np.median([r["err_mm"] for r in ok])) if ok else None,
        "centerline_err_mm_max": float(np.max([r["err_mm"] for r in ok])) if ok else None,
        "ordering_monotonic_pct": 100.0 * sum(r["monotonic"] for r in ok) / len(rows),
        "true_crossings": n_true,
        "over_under_right_pct": 100.0 * sum(r.get("right", 0) for r in rows) / max(n_true, 1),
        "over_under_wrong": sum(r.get("wrong", 0) for r in rows),
        "crossings_missed": sum(r.get("missed", 0) for r in rows)
        + sum(r["true_crossings"] for r in rows if "err_mm" not in r),
        "false_crossings": sum(r.get("false", 0) for r in rows),
        "latency_ms_median": float(np.median(totals)) if totals else None,
        "latency_ms_p90": float(np.percentile(totals, 90)) if totals else None,
        "cpu_ms_median": float(np.median(cpus)) if cpus else None,
        "load_average": list(__import__("os").getloadavg()),
        "stage_clock": "cpu" if args.cpu_stages else "wall",
        "stage_ms_median": {k: float(np.median(v)) for k, v in stage_ms.items()},
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    from core.data.atomic import atomic_write_json

    atomic_write_json(args.out, summary)
    print(json.dumps({k: v for k, v in summary.items() if k != "rows"}, indent=1))


if __name__ == "__main__":
    main()
