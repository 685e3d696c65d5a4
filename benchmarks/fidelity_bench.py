"""Twin fidelity on the paper preset: how far the twin drifts from the world rope, and how well
what a rig observes (wrist cameras, later snapshots) tracks that drift.

For every chosen demo of the paper preset (generated when missing, then processed):
- physics only: the twin replayed from the TRUE start (ground_truth/particles100) vs the world
  rope per frame; with perception: the demo's processed playback (perceived start) vs the world;
- at each later snapshot and at the end of the first macro action (its first later snapshot);
- the wrist IoU / chamfer and the later-snapshot distance of each playback, and of the true rope
  itself (what the observations give when the twin is perfect);
- correlation over demos (and over frames) of the observed measures with the true drift.

    .venv/bin/python benchmarks/fidelity_bench.py --dataset sessions/paper --every 12 \\
        --offsets 0,1,2 --json benchmarks/results/fidelity_paper_24.json \\
        --plot docs/results/fidelity/paper_24

`--every K --offsets 0,1,..` takes the demos whose plan index i has i % K in offsets
(`--every 1` all 96). The train/val demos cycle over rope_a, rope_b, rope_c, so K = 12 with
offsets 0,1,2 takes the three alike (plus rope_d's test demos at those indices).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from bench_machine import describe


def _load() -> str:
    try:
        return " ".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:
        return "?"


def generate(dataset: Path, every: int, offsets: list[int], workers: int, seed: int) -> dict:
    """Make the chosen demos of the paper preset (those present are kept); their timings."""
    from core.synth.generate import PRESETS, generate_dataset, plan_dataset

    plan = plan_dataset(PRESETS["paper"], seed)
    ids = [s.demo_id for i, s in enumerate(plan) if i % every in offsets]
    made: list[dict] = []
    t0 = time.perf_counter()
    generate_dataset(dataset, "paper", workers=workers, seed=seed, only=ids, on_demo=made.append)
    return {
        "demos": ids,
        "generated_now": len(made),
        "wall_s": time.perf_counter() - t0,
        "per_demo_s": {r["demo_id"]: r["seconds"] for r in made},
        "stages_median_s": {
            k: float(np.median([r["timings"].get(k, 0.0) for r in made]))
            for k in (made[0]["timings"] if made else {})
        },
    }


def _first_snapshot_frame(demo) -> int | None:
    from core.data.later_snapshots import later_snapshot_frames

    frames = later_snapshot_frames(demo.path)
    return frames[0] if frames else None


def measure(demo, frame_step: int) -> dict:
    """All fidelity numbers of one demo (see the module docstring)."""
    from core.fidelity.drift import load_observations_for, measure_drift
    from core.fidelity.rope_distance import resample_trajectory
    from core.sim.derived import read_playback
    from core.sim.playback import playback

    t0 = time.perf_counter()
    obs = load_observations_for(demo)
    t_obs = time.perf_counter() - t0
    pb = read_playback(demo)
    start = demo.ground_truth("particles100").astype(np.float64)
    t1 = time.perf_counter()
    phys = playback(start, demo.poses(), demo.rope_params(), settle_seconds=0.5)
    t_play = time.perf_counter() - t1
    truth100 = resample_trajectory(obs.truth, 100)
    out = {"id": demo.id, "rope": demo.meta.rope_id, "split": demo.meta.split}
    t2 = time.perf_counter()
    for name, res in (("physics", phys), ("perception", pb)):
        d = measure_drift(obs, res.particles, res.gripper_poses, res.openness, frame_step)
        out[name] = d
    out["true_rope"] = measure_drift(obs, truth100, pb.gripper_poses, pb.openness, frame_step)
    out["timing_s"] = {
        "observations": t_obs,
        "physics_playback": t_play,
        "measures_3x": time.perf_counter() - t2,
    }
    out["first_action_frame"] = _first_snapshot_frame(demo)
    out["n_frames"] = int(demo.meta.n_frames)
    out["world_factors"] = demo.ground_truth("world_rope").get("factors")
    return out


def _corr(x: list[float], y: list[float]) -> dict:
    from scipy import stats

    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 4:
        return {"n": int(ok.sum())}
    return {
        "n": int(ok.sum()),
        "pearson": float(stats.pearsonr(x[ok], y[ok])[0]),
        "spearman": float(stats.spearmanr(x[ok], y[ok])[0]),
    }


def _nan(v):
    return np.nan if v is None else v


def summarize(rows: list[dict]) -> dict:
    """Tables and correlations over demos (distances in mm)."""
    out: dict = {}
    for name in ("physics", "perception"):
        t_mean = [1000 * r[name]["summary"]["truth_mean_m"] for r in rows]
        t_last = [1000 * r[name]["summary"]["truth_last_m"] for r in rows]
        first = [
            1000 * r[name]["truth"]["mean_m"][r["first_action_frame"]]
            for r in rows
            if r["first_action_frame"] is not None
        ]
        f0 = [1000 * r[name]["truth"]["mean_m"][0] for r in rows]
        snaps_truth = [1000 * s["truth_mean_m"] for r in rows for s in r[name]["snapshots"]]
        snaps_seen = [1000 * s["mean_m"] for r in rows for s in r[name]["snapshots"]]
        agree = [s["overunder_agree"] for r in rows for s in r[name]["snapshots"]]
        iou = [_nan(r[name]["summary"]["wrist_iou"]) for r in rows]
        cham = [_nan(r[name]["summary"]["wrist_chamfer_px"]) for r in rows]
        frame_iou, frame_truth = [], []
        for r in rows:
            w, t = r[name]["wrist"], r[name]["truth"]["mean_m"]
            for f, v in zip(w["frames"], w["iou"], strict=True):
                if v is not None and f < len(t):
                    frame_iou.append(v)
                    frame_truth.append(1000 * t[f])

        def stats(v):
            v = np.asarray(v, float)
            v = v[np.isfinite(v)]
            if not len(v):
                return None
            return {"mean": float(v.mean()), "median": float(np.median(v)), "max": float(v.max())}

        out[name] = {
            "truth_frame0_mm": stats(f0),
            "truth_mean_over_frames_mm": stats(t_mean),
            "truth_end_of_first_action_mm": stats(first),
            "truth_last_frame_mm": stats(t_last),
            "truth_at_later_snapshots_mm": stats(snaps_truth),
            "snapshot_distance_mm": stats(snaps_seen),
            "overunder_agree": f"{sum(agree)}/{len(agree)}",
            "wrist_iou": stats(iou),
            "wrist_chamfer_px": stats(cham),
            "corr_demos_wrist_iou_vs_truth_mean": _corr(iou, t_mean),
            "corr_demos_wrist_chamfer_vs_truth_mean": _corr(cham, t_mean),
            "corr_frames_wrist_iou_vs_truth": _corr(frame_iou, frame_truth),
            "corr_snapshots_distance_vs_truth": _corr(snaps_seen, snaps_truth),
        }
    out["per_rope"] = {}
    for rope in sorted({r["rope"] for r in rows}):
        mine = [r for r in rows if r["rope"] == rope]
        out["per_rope"][rope] = {
            "demos": len(mine),
            "world_factors": mine[0]["world_factors"],
            **{
                f"{name}_{key}_mm": float(np.mean([1000 * r[name]["summary"][key] for r in mine]))
                for name in ("physics", "perception")
                for key in ("truth_mean_m", "truth_last_m")
            },
            "physics_first_action_mm": float(
                np.mean(
                    [
                        1000 * r["physics"]["truth"]["mean_m"][r["first_action_frame"]]
                        for r in mine
                        if r["first_action_frame"] is not None
                    ]
                    or [np.nan]
                )
            ),
        }
    tr = [r["true_rope"] for r in rows]
    out["true_rope"] = {
        "wrist_iou_mean": float(np.nanmean([_nan(t["summary"]["wrist_iou"]) for t in tr])),
        "wrist_chamfer_px_mean": float(
            np.nanmean([_nan(t["summary"]["wrist_chamfer_px"]) for t in tr])
        ),
        "perceived_snapshot_vs_truth_mm": float(
            np.mean([1000 * s["mean_m"] for t in tr for s in t["snapshots"]] or [np.nan])
        ),
        "overunder_agree": (
            f"{sum(s['overunder_agree'] for t in tr for s in t['snapshots'])}/"
            f"{sum(len(t['snapshots']) for t in tr)}"
        ),
    }
    return out


def plot(rows: list[dict], prefix: Path) -> list[str]:
    """Drift curves (physics-only vs perception) and the observed-vs-true scatter plots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prefix.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    for name, colour in (("physics", "tab:blue"), ("perception", "tab:orange")):
        for r in rows:
            t = np.arange(len(r[name]["truth"]["mean_m"])) / 30.0
            ax[0].plot(t, 1000 * np.asarray(r[name]["truth"]["mean_m"]), color=colour, alpha=0.35)
        ax[0].plot([], [], color=colour, label=f"twin from {name} start")
    ax[0].set(xlabel="time (s)", ylabel="twin vs world (mm)", title="drift per demo")
    ax[0].legend()
    for name, marker in (("physics", "o"), ("perception", "x")):
        x = [1000 * r[name]["summary"]["truth_mean_m"] for r in rows]
        y = [_nan(r[name]["summary"]["wrist_iou"]) for r in rows]
        ax[1].scatter(x, y, marker=marker, label=name)
        sx = [1000 * s["truth_mean_m"] for r in rows for s in r[name]["snapshots"]]
        sy = [1000 * s["mean_m"] for r in rows for s in r[name]["snapshots"]]
        ax[2].scatter(sx, sy, marker=marker, label=name)
    ax[1].set(xlabel="true drift, mean over frames (mm)", ylabel="wrist IoU, mean",
              title="wrist IoU vs true drift (per demo)")  # fmt: skip
    ax[2].set(xlabel="true drift at the snapshot (mm)", ylabel="twin vs perceived snapshot (mm)",
              title="later snapshot vs true drift")  # fmt: skip
    lim = max([1.0, *ax[2].get_xlim(), *ax[2].get_ylim()])
    ax[2].plot([0, lim], [0, lim], "k:", lw=1)
    for a in ax[1:]:
        a.legend()
    fig.tight_layout()
    out = f"{prefix}_drift.png"
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return [out]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dataset", type=Path, required=True, help="paper dataset (made if missing)")
    ap.add_argument("--every", type=int, default=1, help="every K-th demo of the 96")
    ap.add_argument(
        "--offsets",
        default="0",
        help="comma-separated i %% K kept (train/val cycle over 3 ropes: with K = 12, "
        "offsets 0,1,2 take rope_a, rope_b, rope_c alike)",
    )
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frame-step", type=int, default=1, help="wrist frames: every k-th")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--plot", type=Path, default=None, help="prefix of the PNGs")
    args = ap.parse_args()

    from tqdm import tqdm

    from core.data.store import Dataset
    from core.pipeline import process_dataset

    load0 = _load()
    offsets = [int(v) for v in args.offsets.split(",")]
    gen = generate(args.dataset, args.every, offsets, args.workers, args.seed)
    t0 = time.perf_counter()
    outcomes = process_dataset(args.dataset, demo_ids=gen["demos"], workers=1, progress=True)
    t_process = time.perf_counter() - t0
    failed = {k: o.traceback for k, o in outcomes.items() if not o.ok}
    ds = Dataset.open(args.dataset)
    rows = []
    for demo_id in tqdm([d for d in gen["demos"] if d not in failed], desc="fidelity"):
        rows.append(measure(ds.demo(demo_id), args.frame_step))
    result = {
        "machine": f"{describe()}, load average {load0} at start, {_load()} at end",
        "dataset": str(args.dataset),
        "every": args.every,
        "offsets": offsets,
        "frame_step": args.frame_step,
        "generation": gen,
        "process_wall_s": t_process,
        "failed": failed,
        "summary": summarize(rows),
        "per_demo": [
            {
                "id": r["id"],
                "rope": r["rope"],
                "split": r["split"],
                "world_factors": r["world_factors"],
                "n_frames": r["n_frames"],
                "first_action_frame": r["first_action_frame"],
                "timing_s": r["timing_s"],
                **{n: r[n]["summary"] for n in ("physics", "perception", "true_rope")},
            }
            for r in rows
        ],
    }
    if args.plot is not None:
        result["plots"] = plot(rows, args.plot)
    text = json.dumps(result, indent=1, default=float)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text)
    print(json.dumps(result["summary"], indent=1, default=float))


if __name__ == "__main__":
    main()
