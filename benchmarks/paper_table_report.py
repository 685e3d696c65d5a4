"""docs/results.md's table from the files `benchmarks/paper_table.py eval` wrote (issue 17).

    python benchmarks/paper_table_report.py RESULTS_DIR [--out DIR]

RESULTS_DIR holds metrics.json, l1_curves.csv (and train_curves.csv). Writes into --out
(default RESULTS_DIR): table.md (the table, the paired tests, timings, closed loop), report.json
(the same numbers), l1_per_step.png (L1 along the chunk, mean over seeds and demos, band =
std over seeds) and train_curves.png. L1 at the chunk end is pooled over seeds x test demos
(mean ± std); "seed spread" is the std of the per-seed means. Paired tests between variants are
over test demos (each demo's L1 averaged over seeds): Wilcoxon signed-rank and paired t-test
(scipy.stats).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

PAPER = {  # the paper's Table (RTX 4060 Ti): L1 1e-3 mean ± std, ms per step, peak MB
    "particles": {"l1": (9.70, 7.95), "ms": (2.95, 0.05), "mb": 334.40},
    "vision": {"l1": (14.02, 8.44), "ms": (21.34, 0.21), "mb": 623.66},
}
ORDER = ("particles", "vision", "rgbd")


def per_demo_l1(metrics: dict) -> dict[str, dict[int, dict[str, float]]]:
    """{variant: {seed: {demo: L1 at the chunk end, 1e-3}}}."""
    out: dict[str, dict[int, dict[str, float]]] = defaultdict(dict)
    for r in metrics["runs"].values():
        t = r["test"]
        out[r["variant"]][int(r["seed"])] = dict(
            zip(t["demo_ids"], t["l1_end_of_chunk_per_demo_1e-3"], strict=True)
        )
    return out


def l1_summary(by_seed: dict[int, dict[str, float]]) -> dict:
    pooled = np.array([v for d in by_seed.values() for v in d.values()])
    seed_means = np.array([np.mean(list(d.values())) for d in by_seed.values()])
    return {
        "mean": float(pooled.mean()),
        "std": float(pooled.std()),
        "n": int(pooled.size),
        "n_seeds": len(by_seed),
        "seed_spread": float(seed_means.std()),
    }


def paired_tests(l1: dict[str, dict[int, dict[str, float]]]) -> list[dict]:
    """Each pair of variants over the test demos both have (seed-averaged per demo)."""
    from scipy import stats

    avg = {
        v: {
            demo: float(np.mean([s[demo] for s in seeds.values() if demo in s]))
            for demo in set().union(*(s.keys() for s in seeds.values()))
        }
        for v, seeds in l1.items()
    }
    rows = []
    for a, b in itertools.combinations([v for v in ORDER if v in avg], 2):
        demos = sorted(set(avg[a]) & set(avg[b]))
        x = np.array([avg[a][d] for d in demos])
        y = np.array([avg[b][d] for d in demos])
        row = {"a": a, "b": b, "n_demos": len(demos), "mean_diff_1e-3": float((x - y).mean())}
        if len(demos) >= 2 and np.any(x != y):
            row["wilcoxon_p"] = float(stats.wilcoxon(x, y).pvalue)
            row["ttest_rel_p"] = float(stats.ttest_rel(x, y).pvalue)
        rows.append(row)
    return rows


def closed_loop_summary(metrics: dict) -> dict[str, dict]:
    """{variant: knot-undone rate and final distance pooled over seeds x demos, or why not}."""
    per: dict[str, list[dict]] = defaultdict(list)
    skipped: dict[str, str] = {}
    for r in metrics["runs"].values():
        cl = r.get("closed_loop") or {"skipped": "not run"}
        if "per_demo" in cl:
            per[r["variant"]].extend(cl["per_demo"])
        else:
            skipped[r["variant"]] = cl.get("skipped") or cl.get("error", "?")
    out: dict[str, dict] = {}
    for v, rows in per.items():
        dist = np.array([d["final_distance_to_human_mm"] for d in rows])
        out[v] = {
            "knot_undone_rate": float(np.mean([d["knot_undone"] for d in rows])),
            "final_distance_mm": {"mean": float(dist.mean()), "std": float(dist.std())},
            "n": len(rows),
        }
    for v, why in skipped.items():
        out.setdefault(v, {"skipped": why})
    human = metrics.get("closed_loop_human") or {}
    if "per_demo" in human:
        out["human"] = {
            "knot_undone_rate": human["knot_undone_rate"],
            "final_distance_mm": human["final_distance_to_human_mm"],
            "n": human["n_demos"],
        }
    return out


def headline_timing(rows: list[dict]) -> dict | None:
    ok = [t for t in rows if "error" not in t]
    return min(ok, key=lambda t: t["mean_ms"]) if ok else None


def _pm(m: float, s: float, d: int = 2) -> str:
    return f"{m:.{d}f} ± {s:.{d}f}"


def write_table(metrics: dict, report: dict) -> str:
    t = metrics.get("train", {})
    budget = t.get("budget_s")
    lines = [
        f"Card: {metrics['card']}; torch {metrics['torch']}; data: {metrics['data']['file']} "
        f"({metrics['data']['n_demos']} {metrics['data']['split']} demos); training budget "
        f"{'?' if budget is None else f'{budget:.0f} s'} wall for all runs in parallel.",
        "",
        "| policy | seeds | L1 (1e-3) end of k=20 chunk | seed spread | closed loop: knot undone "
        "| final rope to human's (mm) | inference ms/step, batch 1 | peak MB | paper L1 "
        "| paper ms | paper MB |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for v in [v for v in ORDER if v in report["l1"]]:
        s, cl = report["l1"][v], report["closed_loop"].get(v, {})
        head = report["timing"].get(v)
        paper = PAPER.get(v)
        knot = f"{cl['knot_undone_rate']:.0%} (n={cl['n']})" if "n" in cl else "not run"
        dist = (
            _pm(cl["final_distance_mm"]["mean"], cl["final_distance_mm"]["std"], 1)
            if "n" in cl
            else "-"
        )
        ms = (
            f"{_pm(head['mean_ms'], head['std_ms'], 3)} ({head['mode']} {head['dtype']})"
            if head
            else "-"
        )
        peak = f"{head['peak_mb']:.1f}" if head and head.get("peak_mb") is not None else "-"
        ref = f"{_pm(*paper['l1'])} | {_pm(*paper['ms'])} | {paper['mb']}" if paper else "- | - | -"
        lines.append(
            f"| {v} | {s['n_seeds']} | {_pm(s['mean'], s['std'])} | {s['seed_spread']:.2f} | "
            f"{knot} | {dist} | {ms} | {peak} | {ref} |"
        )
    orig = metrics.get("original_act", {})
    if orig.get("timings"):
        o = orig["timings"][0]
        peak = o["peak_mb_above_weights"] + o["weights_mb"]
        lines.append(
            f"| original ACT (vision, eager fp32) | - | - | - | - | - | "
            f"{_pm(o['ms_mean'], o['ms_std'], 3)} | {peak:.1f} | - | - | - |"
        )
    human = report["closed_loop"].get("human")
    if human:
        d = human["final_distance_mm"]["mean"]
        lines += [
            "",
            f"Human's actions through the same closed loop: knot undone "
            f"{human['knot_undone_rate']:.0%}, final rope {d:.2f} mm from the playback's "
            f"(n={human['n']}).",
        ]
    skipped = {v: c["skipped"] for v, c in report["closed_loop"].items() if "skipped" in c}
    for v, why in skipped.items():
        lines.append(f"- closed loop not run for {v}: {why}")
    lines += [
        "",
        "Paired tests over test demos (L1 at the chunk end, each demo averaged over seeds):",
        "",
    ]
    for r in report["paired"]:
        p = (f"Wilcoxon p = {r['wilcoxon_p']:.3g}, paired t p = {r['ttest_rel_p']:.3g}"
             if "wilcoxon_p" in r else "no test (identical or too few)")  # fmt: skip
        diff = f"{r['mean_diff_1e-3']:+.2f} (1e-3) over {r['n_demos']} demos"
        lines.append(f"- {r['a']} − {r['b']}: {diff}; {p}")
    lines += ["", "All timings (batch 1, same process):", ""]
    for v, rows in metrics.get("timing", {}).items():
        for t in rows:
            if "error" in t:
                lines.append(f"- {v} {t['mode']} {t['dtype']}: failed {t['error']}")
            else:
                pk = "-" if t["peak_mb"] is None else f"{t['peak_mb']:.1f}"
                ms = _pm(t["mean_ms"], t["std_ms"], 3)
                lines.append(f"- {v} {t['mode']} {t['dtype']}: {ms} ms, peak {pk} MB")
    return "\n".join(lines) + "\n"


def plot_l1(curves: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by: dict[tuple[str, int], dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    with curves.open() as fh:
        for row in csv.DictReader(fh):
            by[(row["variant"], int(row["seed"]))][int(row["step"])].append(float(row["l1_1e-3"]))
    fig, ax = plt.subplots(figsize=(6, 4))
    for v in ORDER:
        seeds = [s for (vv, s) in by if vv == v]
        if not seeds:
            continue
        steps = sorted(by[(v, seeds[0])])
        per_seed = np.array([[np.mean(by[(v, s)][k]) for k in steps] for s in seeds])
        m, sd = per_seed.mean(axis=0), per_seed.std(axis=0)
        ax.plot(steps, m, marker="o", ms=3, label=f"{v} ({len(seeds)} seeds)")
        ax.fill_between(steps, m - sd, m + sd, alpha=0.2)
    ax.set_xlabel("step along the chunk (from t = 0)")
    ax.set_ylabel("L1 (1e-3), mean over test demos")
    ax.legend()
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def plot_training(curves: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs: dict[str, list[tuple[float, float]]] = defaultdict(list)
    with curves.open() as fh:
        for row in csv.DictReader(fh):
            runs[f"{row['variant']} s{row['seed']}"].append(
                (float(row["step"]), float(row["val_loss"]))
            )
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, pts in sorted(runs.items()):
        ax.plot(*zip(*pts, strict=True), label=name)
    ax.set_xlabel("step")
    ax.set_ylabel("validation loss")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def build_report(results: Path) -> tuple[dict, dict]:
    metrics = json.loads((results / "metrics.json").read_text())
    l1 = per_demo_l1(metrics)
    report = {
        "l1": {v: l1_summary(s) for v, s in l1.items()},
        "paired": paired_tests(l1),
        "closed_loop": closed_loop_summary(metrics),
        "timing": {v: headline_timing(rows) for v, rows in metrics.get("timing", {}).items()},
        "paper": PAPER,
    }
    return metrics, report


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("results", type=Path, help="folder with metrics.json and l1_curves.csv")
    ap.add_argument("--out", type=Path, default=None, help="where to write (default: results)")
    a = ap.parse_args(argv)
    out = a.out or a.results
    out.mkdir(parents=True, exist_ok=True)
    metrics, report = build_report(a.results)
    text = write_table(metrics, report)
    (out / "table.md").write_text(text)
    (out / "report.json").write_text(json.dumps(report, indent=2))
    plot_l1(a.results / "l1_curves.csv", out / "l1_per_step.png")
    if (a.results / "train_curves.csv").is_file():
        plot_training(a.results / "train_curves.csv", out / "train_curves.png")
    print(text)


if __name__ == "__main__":
    main()
