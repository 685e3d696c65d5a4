"""trace_mask on the hard case classes (core.synth.trace_cases): accuracy per class and speed.

Per case: path count right, instance DICE (each path drawn at the traced width inside the mask,
matched one-to-one to the true ropes; unmatched paths or ropes count 0) and "right" (path count
right and every rope followed end to end by one path: mean distance < w/4, farthest < w).
Speed: process CPU time of trace_mask per 672 x 896 mask, median over the set, and per stage.
With --snapshots the single-rope cases are also rendered as 4-view RGB-D snapshots (the rope's
width is 10 mm) and run through perceive: centerline error and over/under per crossing.

    .venv/bin/python benchmarks/trace_cases_bench.py                 # masks only
    .venv/bin/python benchmarks/trace_cases_bench.py --snapshots     # + RGB-D through perceive
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np
from bench_machine import describe

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def instance_dice(paths: list[np.ndarray], width: float, case) -> tuple[float, list[float]]:
    """Mean DICE of paths against the true ropes, matched one-to-one (Hungarian); the divisor
    is the larger of the two counts, so a spurious or a missing path costs one rope's worth."""
    from scipy.optimize import linear_sum_assignment

    from core.synth.trace_cases import _draw

    mask = case.mask() > 0
    truth = case.instances()
    pred = [_draw(case.shape, p, width) & mask for p in paths]
    D = np.zeros((len(truth), len(pred)))
    for i, t in enumerate(truth):
        for j, p in enumerate(pred):
            D[i, j] = 2.0 * np.logical_and(t, p).sum() / max(t.sum() + p.sum(), 1)
    if not pred:
        return 0.0, [0.0] * len(truth)
    ri, ci = linear_sum_assignment(-D)
    per = [0.0] * len(truth)
    for i, j in zip(ri, ci, strict=True):
        per[i] = float(D[i, j])
    return float(sum(per) / max(len(truth), len(pred))), per


def follows(path: np.ndarray, rope: np.ndarray, w: float) -> bool:
    """The path runs along the whole rope: mean distance both ways < w/4, farthest rope point
    from the path < w (ends included), farthest path point from the rope < w."""
    from scipy.spatial import cKDTree

    from core.synth.trace_cases import _densify

    r = _densify(rope[:, :2], 1.0)
    p = _densify(path, 1.0) if len(path) > 1 else path
    d_rp, _ = cKDTree(p).query(r)
    d_pr, _ = cKDTree(r).query(p)
    return bool(0.5 * (d_rp.mean() + d_pr.mean()) < 0.25 * w and d_rp.max() < w and d_pr.max() < w)


def case_right(paths: list[np.ndarray], case) -> bool:
    if len(paths) != len(case.ropes):
        return False
    used: set[int] = set()
    for rope in case.ropes:
        hit = [k for k, p in enumerate(paths) if k not in used and follows(p, rope, case.width)]
        if not hit:
            return False
        used.add(hit[0])
    return True


def run_masks(cases, repeats: int) -> list[dict]:
    from core.perception.errors import PerceptionError
    from core.perception.trace import trace_mask_detailed

    rows = []
    for case in cases:
        mask = case.mask()
        row = {"name": case.name, "kind": case.kind, "width": case.width, **case.params}
        row["ropes"] = len(case.ropes)
        try:
            cpu, stages = [], []
            for _ in range(repeats):
                c0 = time.process_time()
                paths, info = trace_mask_detailed(mask)
                cpu.append(1000.0 * (time.process_time() - c0))
                stages.append(info.get("timings_ms", {}))
        except PerceptionError as exc:
            row.update(error=str(exc), paths=0, dice=0.0, right=False, count_right=False)
            rows.append(row)
            continue
        pts = [p.pts for p in paths]
        dice, per = instance_dice(pts, info["width"], case)
        row.update(
            paths=len(pts),
            count_right=len(pts) == len(case.ropes),
            dice=dice,
            right=case_right(pts, case),
            cpu_ms=statistics.median(cpu),
            stage_ms={k: statistics.median(s.get(k, 0.0) for s in stages) for k in stages[0]},
        )
        rows.append(row)
        print(
            f"{case.name:28s} paths {len(pts)}/{len(case.ropes)}  dice {dice:.3f}  "
            f"right {row['right']!s:5s} {row['cpu_ms']:6.1f} ms",
            flush=True,
        )
    return rows


def summarise(rows: list[dict], key: str = "kind") -> dict:
    out = {}
    for k in sorted({r[key] for r in rows}):
        sel = [r for r in rows if r[key] == k]
        out[str(k)] = {
            "cases": len(sel),
            "right": sum(r["right"] for r in sel),
            "count_right": sum(r["count_right"] for r in sel),
            "dice_mean": float(np.mean([r["dice"] for r in sel])),
            "dice_min": float(np.min([r["dice"] for r in sel])),
        }
    return out


def run_snapshots(cases, out: Path, renders: int) -> list[dict]:
    """Single-rope cases as 4-view RGB-D snapshots (rope width 10 mm) through perceive, each
    rendered `renders` times (camera poses and depth noise differ)."""
    from benchmarks.perception_bench import match_crossings, sym_mean_dist, true_fractions
    from core.perception import PerceptionError, load_snapshot, perceive
    from core.synth.knots import find_crossings
    from core.synth.render import default_wrist_cameras, render_snapshot

    rows = []
    for case in (c for c in cases if len(c.ropes) == 1):
        c = case.ropes[0] * (0.010 / case.width)  # metres: the rope is 10 mm wide
        c[:, :2] -= c[:, :2].mean(0)
        truth = [t.to_dict() for t in find_crossings(c, min_separation=0.01)]
        for k in range(renders):
            rng = np.random.default_rng([zlib.crc32(case.name.encode()), k])
            name = f"{case.name}_r{k}"
            cams = default_wrist_cameras(4, 640, 480, rng=rng, jitter=0.01)
            d = render_snapshot(out / name, c, 0.005, (0.8, 0.3, 0.2), cams, rng=rng)
            row = {"name": name, "kind": case.kind, "true_crossings": len(truth), **case.params}
            try:
                snap = load_snapshot(d)
                c0 = time.process_time()
                res = perceive(snap, segmenter="plane")
                row["cpu_ms"] = 1000.0 * (time.process_time() - c0)
            except PerceptionError as exc:
                row.update(error=str(exc), missed=len(truth))
                rows.append(row)
                print(f"{name}: ERROR {exc}", flush=True)
                continue
            s = true_fractions(res.particles, c)
            right, wrong, missed, false = match_crossings(res.crossings, truth, bool(s[-1] < s[0]))
            row.update(
                err_mm=1000 * sym_mean_dist(res.particles, c),
                monotonic=bool(np.all(np.diff(s) > -0.005) or np.all(np.diff(s) < 0.005)),
                right=right,
                wrong=wrong,
                missed=missed,
                false=false,
                stage_ms=res.diagnostics.timings_ms,
            )
            rows.append(row)
            print(
                f"{name:30s} err {row['err_mm']:5.2f} mm mono {row['monotonic']!s:5s} "
                f"x {right}/{len(truth)} wrong {wrong} missed {missed} false {false}",
                flush=True,
            )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="case_set seed")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per mask (median kept)")
    ap.add_argument("--only", default="", help="comma list of case-name prefixes to run")
    ap.add_argument(
        "--snapshots", action="store_true", help="also run the 1-rope cases (w16) through perceive"
    )
    ap.add_argument("--renders", type=int, default=3, help="RGB-D renders per snapshot case")
    ap.add_argument(
        "--out", type=Path, default=ROOT / "benchmarks" / "results" / "trace_cases.json"
    )
    args = ap.parse_args()

    from core.synth.trace_cases import case_set

    cases = case_set(args.seed)
    if args.only:
        pre = tuple(args.only.split(","))
        cases = [c for c in cases if c.name.startswith(pre)]
    from core.perception.trace import trace_mask

    trace_mask(cases[0].mask())  # warm-up: imports
    rows = run_masks(cases, args.repeats)
    ok = [r for r in rows if "cpu_ms" in r]
    stage_keys = ok[0]["stage_ms"].keys() if ok else []
    summary = {
        "machine": describe(),
        "load_average": list(os.getloadavg()),
        "cases": len(rows),
        "right": sum(r["right"] for r in rows),
        "count_right": sum(r["count_right"] for r in rows),
        "dice_mean": float(np.mean([r["dice"] for r in rows])),
        "cpu_ms_median": float(np.median([r["cpu_ms"] for r in ok])) if ok else None,
        "cpu_ms_p90": float(np.percentile([r["cpu_ms"] for r in ok], 90)) if ok else None,
        "stage_ms_median": {
            k: float(np.median([r["stage_ms"][k] for r in ok])) for k in stage_keys
        },
        "per_class": summarise(rows),
        "per_width": summarise(rows, "width"),
        "per_angle": summarise([r for r in rows if "angle" in r], "angle"),
        "rows": rows,
    }
    if args.snapshots:
        with tempfile.TemporaryDirectory(prefix="ropetwin-tracecases-") as tmp:
            snaps = run_snapshots([c for c in cases if c.width == 16], Path(tmp), args.renders)
        summary["snapshots"] = snaps
        per = {}
        for r in snaps:
            p = per.setdefault(r["kind"], {"snapshots": 0, "crossings": 0, "right": 0})
            p["snapshots"] += 1
            p["crossings"] += r["true_crossings"]
            p["right"] += r.get("right", 0)
            for k in ("wrong", "missed", "false"):
                p[k] = p.get(k, 0) + r.get(k, 0)
            p.setdefault("err_mm", []).append(r.get("err_mm", float("nan")))
            p["monotonic"] = p.get("monotonic", 0) + bool(r.get("monotonic", False))
        for p in per.values():
            p["err_mm_mean"] = float(np.nanmean(p.pop("err_mm")))
        summary["snapshots_per_class"] = per
    args.out.parent.mkdir(parents=True, exist_ok=True)
    from core.data.atomic import atomic_write_json

    atomic_write_json(args.out, summary)
    brief = {k: v for k, v in summary.items() if k not in ("rows", "snapshots")}
    print(json.dumps(brief, indent=1))


if __name__ == "__main__":
    main()
