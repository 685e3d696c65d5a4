"""Fit one rope of a dataset (`ropetwin fit-rope`): pick its demos, search its parameters
(core.fidelity.sysid), score nominal vs fitted vs re-grounded twins on the demos outside the fit,
write a report (JSON + PNG) and append the result as the rope's new current parameter version.

Scores per held-out demo and twin: the drift measures of core.fidelity.drift, the world-truth
distance at the end of the first macro action (its first later snapshot; synthetic demos) and
PhysTwin's three (Jiang et al. 2025): Chamfer distance to the observed rope points (the rope
perceived in each later snapshot), tracking error (mean particle distance to the world rope over
all frames; synthetic demos) and the rendered-mask IoU (wrist cameras).

Nothing is written before every input has been checked; the report is written before the new
version, and the version is made current last (core.data.rope_versions), so a crash leaves the
previous version current.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.data.atomic import atomic_write_bytes, atomic_write_json
from core.data.polyline import length_problem
from core.data.provenance import code_version, now
from core.data.rope_versions import check_physical, rope_dir
from core.fidelity.drift import measure_drift
from core.fidelity.sysid import (
    DIVERGED_SCORE,
    FitConfig,
    FitDemo,
    FitError,
    FitTrace,
    play,
    search,
)
from core.sim.playback import SimulationDiverged

REPORT_FORMAT = "ropetwin-rope-fit"
VARIANTS = ("nominal", "fitted", "reground")


@dataclass
class FitOutcome:
    """A finished fit: the new version's number (None when not saved) and its report."""

    version: int | None
    report: dict[str, Any]
    report_path: Path | None


# ---------------------------------------------------------------------------- choosing demos


def choose_demos(
    dataset: Any, rope_id: str, demo_ids: Sequence[str] | None, eval_ids: Sequence[str] | None
) -> tuple[list[str], list[str]]:
    """(fit demos, held-out demos): by default the rope's train demos and its val/test demos."""
    dataset.rope_params(rope_id)  # KeyError naming the dataset for an unknown rope
    rope_demos = {i.id: i for i in dataset.list_demos() if i.rope_id == rope_id}
    if not rope_demos:
        raise FitError(f"{dataset.path}: rope {rope_id!r} has no demos")
    for d in [*(demo_ids or []), *(eval_ids or [])]:
        if d not in rope_demos:
            where = "no such demo" if d not in dataset else "it is a demo of another rope"
            raise FitError(f"demo {d!r} cannot be used to fit rope {rope_id!r}: {where}")
    fit = (
        list(demo_ids)
        if demo_ids
        else sorted(i for i, m in rope_demos.items() if m.split == "train")
    )
    if not fit:
        raise FitError(
            f"{dataset.path}: rope {rope_id!r} has no train demos; name the demos to fit "
            "with --demo"
        )
    if eval_ids is None:
        held = sorted(i for i, m in rope_demos.items() if m.split in ("val", "test"))
        eval_ids = [i for i in held if i not in fit]
    return fit, list(eval_ids)


def prepare(dataset: Any, ids: Sequence[str], what: str) -> list[FitDemo]:
    """FitDemo of each id; FitError when none of them observed anything."""
    demos = [FitDemo.of(dataset.demo(i)) for i in ids]
    if what == "fit" and not any(d.observed for d in demos):
        raise FitError(
            f"none of the demos {list(ids)} has observations to fit to (wrist cameras with a "
            "calibration, or later snapshots): nothing to compare the twin with"
        )
    return [d for d in demos if d.observed] if what == "fit" else demos


def whole_starts(demos: Sequence[FitDemo], length: float) -> tuple[list[FitDemo], dict[str, str]]:
    """(the demos whose start is the whole rope, {id: why} of the others): a start perceived in
    part (strands of a tight knot in contact, a piece dropped) is another rope, and fitting the
    twin to play it like the world's would fit the perception's error."""
    kept, skipped = [], {}
    for d in demos:
        why = length_problem(d.start, length, "start")
        if why is None:
            kept.append(d)
        else:
            skipped[d.demo_id] = f"{why}: fix its skeleton in the inspector"
    return kept, skipped


# ---------------------------------------------------------------------------------- scores


def chamfer_m(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric Chamfer distance [m] between two point sets: mean nearest distance both ways."""
    from scipy.spatial import cKDTree

    da, _ = cKDTree(b).query(a)
    db, _ = cKDTree(a).query(b)
    return float(0.5 * (da.mean() + db.mean()))


def demo_scores(demo: FitDemo, result: Any, frame_step: int) -> dict[str, Any]:
    """Every score of one twin playback of one demo (module docstring)."""
    d = measure_drift(demo.obs, result.particles, result.gripper_poses, result.openness, frame_step)
    s = d["summary"]
    snaps = d["snapshots"]
    out: dict[str, Any] = {
        "snapshot_mean_m": s["snapshot_mean_m"],
        "snapshot_truth_m": [r.get("truth_mean_m") for r in snaps],
        "snapshot_frames": [r["frame"] for r in snaps],
        "wrist_iou": s["wrist_iou"],
        "wrist_chamfer_px": s["wrist_chamfer_px"],
        "truth_mean_m": s["truth_mean_m"],
        "truth_curve_m": d["truth"]["mean_m"] if d["truth"] else None,
        "first_macro_truth_m": None,
        "chamfer_m": None,
        "tracking_m": s["truth_mean_m"],
        "mask_iou": s["wrist_iou"],
    }
    if d["truth"] and snaps:
        out["first_macro_truth_m"] = d["truth"]["mean_m"][snaps[0]["frame"]]
    if demo.obs.snapshots:
        out["chamfer_m"] = float(
            np.mean(
                [
                    chamfer_m(result.particles[o.frame], o.particles)
                    for o in demo.obs.snapshots
                    if o.frame < len(result.particles)
                ]
            )
        )
    return out


def reground_seeds(demo: FitDemo, length: float) -> dict[int, np.ndarray]:
    """{frame: perceived rope} of the demo's later snapshots inside the trajectory whose rope
    was perceived whole (`core.sim.reground.reground_problem`)."""
    from core.sim.reground import reground_problem

    n = len(demo.poses)
    return {
        o.frame: o.particles
        for o in demo.obs.snapshots
        if 1 <= o.frame < n and reground_problem(o.particles, length) is None
    }


def evaluate_held_out(
    demos: Sequence[FitDemo], nominal: Any, fitted: Any, cfg: FitConfig
) -> dict[str, dict[str, Any]]:
    """{demo: {variant: scores}} for nominal, fitted and fitted + re-grounded twins."""
    if not demos:
        return {}
    rows = [play_each(demos, p, cfg.device) for p in (nominal, fitted)]
    out = {
        d.demo_id: {
            v: None if r is None else demo_scores(d, r, cfg.frame_step)
            for v, r in (("nominal", rows[0][k]), ("fitted", rows[1][k]))
        }
        for k, d in enumerate(demos)
    }
    for d in demos:  # a re-seed pauses every world of a batch: one demo at a time
        seeds = reground_seeds(d, fitted.length)
        if seeds:
            res = play_one(d, fitted, cfg.device, seeds)
            scores = None if res is None else demo_scores(d, res, cfg.frame_step)
            out[d.demo_id]["reground"] = scores
    return out


def play_one(
    demo: FitDemo, params: Any, device: str, seeds: dict | None = None, **sim_options: Any
) -> Any:
    """One demo's playback (re-seeded at `seeds`), or None when the twin's rope diverges on it."""
    reground = None if seeds is None else [seeds]
    try:
        return play([demo], [params], device, reground=reground, **sim_options)[0][0]
    except SimulationDiverged:
        return None


def play_each(demos: Sequence[FitDemo], params: Any, device: str, **sim_options: Any) -> list[Any]:
    """Every demo's playback with `params`: one batch, or (when a rope diverges) one demo at a
    time so that only the lost ones are None (`sim_options` as core.fidelity.sysid.play)."""
    try:
        return play(demos, [params], device, **sim_options)[0]
    except SimulationDiverged:
        return [play_one(d, params, device, **sim_options) for d in demos]


def _mean(values: list[Any]) -> float | None:
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    return float(np.mean(v)) if v else None


def summarize(evals: dict[str, dict[str, Any]]) -> dict[str, dict[str, float | None]]:
    """Mean of each score over the held-out demos, per variant."""
    keys = (
        "first_macro_truth_m",
        "truth_mean_m",
        "snapshot_mean_m",
        "chamfer_m",
        "tracking_m",
        "mask_iou",
        "wrist_chamfer_px",
    )
    out: dict[str, dict[str, float | None]] = {}
    for v in VARIANTS:
        rows = [e[v] for e in evals.values() if e.get(v) is not None]
        lost = sum(v in e and e[v] is None for e in evals.values())  # the twin diverged there
        if rows or lost:
            out[v] = {k: _mean([r[k] for r in rows]) for k in keys}
            out[v]["snapshot_truth_m"] = _mean([x for r in rows for x in r["snapshot_truth_m"]])
            out[v]["demos"] = len(rows)
            out[v]["diverged"] = lost
    return out


# ---------------------------------------------------------------------------------- report


def true_params(dataset: Any, ids: Sequence[str]) -> dict[str, Any] | None:
    """The world rope's hidden parameters (synthetic demos: ground_truth/world_rope.json)."""
    for i in ids:
        truth = dataset.demo(i).ground_truth("world_rope")
        if isinstance(truth, dict):
            return truth
    return None


def plot_report(report: dict[str, Any], path: Path) -> None:
    """objective per generation | parameters before/after/true | held-out drift curves."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    gens = report["trace"]["generations"]
    best = math.inf
    n = 0
    lost: list[int] = []  # generation of each candidate the twin lost (not on the y scale)
    for g, gen in enumerate(gens):
        kept = [f for f in gen["f"] if f < DIVERGED_SCORE]
        lost += [g] * (len(gen["f"]) - len(kept))
        ax[0].scatter([g] * len(kept), kept, s=10, c="0.6")
        best = min(best, min(gen["f"]))
        ax[0].scatter([g], [best], s=25, c="C3")
        n += len(gen["f"])
    if lost:
        top = ax[0].get_ylim()[1]
        ax[0].scatter(lost, [top] * len(lost), marker="x", c="k", label="diverged (scored worst)")
    ax[0].plot(
        range(len(gens)),
        np.minimum.accumulate([min(x["f"]) for x in gens]),
        "C3-",
        label="best so far",
    )
    ax[0].set(
        xlabel="generation (0 = start)",
        ylabel="objective (lower is better)",
        title=f"rope {report['rope_id']}: {n} candidates",
    )
    ax[0].legend()
    keys = report["trace"]["keys"]
    before, after = report["params_before"], report["params_after"]
    x = np.arange(len(keys))
    ax[1].bar(x - 0.2, [math.log10(after[k] / before[k]) for k in keys], 0.4, label="fitted")
    truth = report.get("true_params")
    if truth:
        ax[1].bar(
            x + 0.2, [math.log10(truth[k] / before[k]) for k in keys], 0.4, label="world truth"
        )
    ax[1].axhline(0, c="k", lw=0.8)
    ax[1].set_xticks(x, [k.replace("_", "\n") for k in keys], fontsize=8)
    ax[1].set(ylabel="log10(value / start value)", title="parameters")
    ax[1].legend()
    for v, c in (("nominal", "C0"), ("fitted", "C1"), ("reground", "C2")):
        first = True
        for e in report["held_out"].values():
            curve = (e.get(v) or {}).get("truth_curve_m")
            if curve:
                ax[2].plot(
                    np.arange(len(curve)) / 30.0,
                    1e3 * np.asarray(curve),
                    c,
                    lw=1,
                    label=v if first else None,
                )
                first = False
    ax[2].set(
        xlabel="time [s]",
        ylabel="twin vs world truth [mm]",
        title="held-out demos (synthetic truth)",
    )
    if report["held_out"]:
        ax[2].legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


# -------------------------------------------------------------------------------- fit_rope


def fit_rope(
    dataset: Any,
    rope_id: str,
    demo_ids: Sequence[str] | None = None,
    eval_ids: Sequence[str] | None = None,
    cfg: FitConfig = FitConfig(),
    progress: Callable[[int, int, FitTrace], None] | None = None,
    save: bool = True,
    make_current: bool = True,
) -> FitOutcome:
    """Fit `rope_id`'s parameters on `demo_ids` (default: its train demos), score the result on
    `eval_ids` (default: its val/test demos), write the report and the new version."""
    t0 = time.perf_counter()
    fit_ids, held_ids = choose_demos(dataset, rope_id, demo_ids, eval_ids)
    base_version = dataset.rope_version(rope_id)
    start = dataset.rope_params(rope_id)
    check_physical(start, f"rope {rope_id!r} version {base_version}")
    demos, skipped = whole_starts(prepare(dataset, fit_ids, "fit"), start.length)
    if not demos:
        raise FitError(f"no demo to fit rope {rope_id!r} starts from the whole rope: {skipped}")
    held = prepare(dataset, held_ids, "eval")
    trace = search(demos, start, cfg, progress)
    fitted = start.with_(**(trace.best or {}))
    check_physical(fitted, f"fitted rope {rope_id!r}")
    evals = evaluate_held_out(held, start, fitted, cfg)
    truth = true_params(dataset, fit_ids)
    report = {
        "format": REPORT_FORMAT,
        "rope_id": rope_id,
        "time": now(),
        "code_version": code_version(),
        "base_version": base_version,
        "fit_demos": [d.demo_id for d in demos if d.demo_id not in trace.dropped],
        "dropped_demos": trace.dropped,
        "skipped_demos": skipped,
        "held_out_demos": [d.demo_id for d in held],
        # scored all the same (what a user sees), but their drift is mostly the perception's
        "held_out_partial_starts": whole_starts(held, start.length)[1],
        "config": {**cfg.__dict__, "keys": list(cfg.keys)},
        "trace": trace.to_dict(),
        "objective_before": trace.start_f,
        "objective_after": trace.best_f,
        "params_before": start.to_dict(),
        "params_after": fitted.to_dict(),
        "true_params": truth,
        "held_out": evals,
        "summary": summarize(evals),
        "seconds": time.perf_counter() - t0,
    }
    if not save:
        return FitOutcome(None, report, None)
    folder = rope_dir(dataset.path, rope_id) / "fits" / time.strftime("%Y%m%dT%H%M%S")
    folder = _unique(folder)
    report_path = folder / "report.json"
    atomic_write_json(report_path, report)
    plot_report(report, folder / "report.png")
    info = {
        "report": str(report_path.relative_to(dataset.path)),
        "fit_demos": report["fit_demos"],
        "objective_before": trace.start_f,
        "objective_after": trace.best_f,
        "summary": report["summary"],
    }
    ver = dataset.add_rope_version(rope_id, fitted, "fit-rope", info, make_current=make_current)
    report["version"] = ver.number
    atomic_write_json(report_path, report)
    return FitOutcome(ver.number, report, report_path)


def _unique(folder: Path) -> Path:
    k, out = 1, folder
    while out.exists():
        k += 1
        out = folder.with_name(f"{folder.name}-{k}")
    return out
