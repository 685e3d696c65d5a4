"""`ropetwin drift`: how far the twin drifts from what each demo observed (core.fidelity)."""

from __future__ import annotations

from pathlib import Path

import typer


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{1000 * value:.1f}"


def _num(value: float | None, fmt: str = "{:.2f}") -> str:
    return "-" if value is None else fmt.format(value)


def summary_line(demo_id: str, rope: str, s: dict) -> str:
    """One row of the drift table (distances in mm)."""
    agree = f"{s['overunder_agree']}/{s['snapshots']}" if s["snapshots"] else "-"
    return (
        f"{demo_id:<14} {rope:<8} {_mm(s['truth_mean_m']):>7} {_mm(s['truth_last_m']):>7} "
        f"{_mm(s['snapshot_mean_m']):>7} {_mm(s['snapshot_max_m']):>7} {agree:>5} "
        f"{_num(s['wrist_iou']):>6} {_num(s['wrist_chamfer_px'], '{:.1f}'):>6}"
    )


HEADER = (
    f"{'demo':<14} {'rope':<8} {'truth':>7} {'t_last':>7} {'snap':>7} {'snapmax':>7} "
    f"{'o/u':>5} {'IoU':>6} {'chamf':>6}"
)


def details(doc: dict) -> list[str]:
    """The per-snapshot rows and the per-frame curves of one demo, as text."""
    lines = []
    for r in doc.get("snapshots") or []:
        truth = f", truth {_mm(r.get('truth_mean_m'))} mm" if "truth_mean_m" in r else ""
        lines.append(
            f"  snapshot at frame {r['frame']}: mean {_mm(r['mean_m'])} mm, max "
            f"{_mm(r['max_m'])} mm{' (reversed)' if r['reversed'] else ''}; over/under seen "
            f"{r['overunder_seen'] or '-'} twin {r['overunder_twin'] or '-'} "
            f"{'agree' if r['overunder_agree'] else 'DIFFER'}{truth}"
        )
    w = doc.get("wrist")
    if w:
        for cam, c in w["cameras"].items():
            iou = [v for v in c["iou"] if v is not None]
            if iou:
                lines.append(
                    f"  wrist {cam}: IoU mean {sum(iou) / len(iou):.2f}, min {min(iou):.2f} over "
                    f"{len(iou)} of {len(c['iou'])} frames"
                )
    t = doc.get("truth")
    if t:
        m = t["mean_m"]
        marks = sorted({0, len(m) // 4, len(m) // 2, 3 * len(m) // 4, len(m) - 1})
        curve = ", ".join(f"f{i} {_mm(m[i])}" for i in marks)
        lines.append(f"  twin vs world truth (mm): {curve}")
    lines += [f"  problem: {p}" for p in doc.get("problems", [])]
    return lines


def plot_drift(doc: dict, out: Path, fps: float = 30.0) -> Path:
    """Per-frame curves of one demo (truth distance, wrist IoU) and the snapshot distances."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.5))
    t = doc.get("truth")
    if t:
        ax.plot([i / fps for i in range(len(t["mean_m"]))], [1000 * v for v in t["mean_m"]],
                label="twin vs world truth (mm)")  # fmt: skip
    snaps = doc.get("snapshots") or []
    if snaps:
        ax.plot([r["frame"] / fps for r in snaps], [1000 * r["mean_m"] for r in snaps], "o",
                label="twin vs later snapshot (mm)")  # fmt: skip
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance (mm)")
    w = doc.get("wrist")
    if w:
        ax2 = ax.twinx()
        ax2.plot([f / fps for f in w["frames"]], [v if v is not None else float("nan")
                 for v in w["iou"]], color="tab:green", alpha=0.7, label="wrist IoU")  # fmt: skip
        ax2.set_ylim(0, 1)
        ax2.set_ylabel("wrist IoU")
        ax2.legend(loc="upper right")
    ax.legend(loc="upper left")
    ax.set_title(f"drift of the twin: {doc.get('demo_id', '')}")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to the main app."""

    @app.command()
    def drift(
        dataset: Path = typer.Argument(..., help="Dataset folder (processed: derived/ exists)."),
        demo: list[str] = typer.Option(
            None, "--demo", help="Only this demo (repeatable); also prints its details."
        ),
        recompute: bool = typer.Option(
            False, "--recompute", help="Measure again even when derived/drift.json is current."
        ),
        plot: Path = typer.Option(
            None, "--plot", help="With one --demo: write its drift curves to this PNG."
        ),
    ) -> None:
        """Print the twin's drift per demo (from derived/drift.json, measured when missing or
        stale): vs world truth (synthetic: mean over frames and at the last frame, mm), vs
        later snapshots (mean, max mm; over/under sequences agreeing), wrist-camera IoU and
        chamfer (px) of the projected twin vs the rope's pixels."""
        from core.data.errors import DemoFormatError
        from core.data.store import Dataset, DemoNotFoundError
        from core.fidelity.drift import drift_demo, drift_is_current, has_observations, read_drift

        try:
            ds = Dataset.open(dataset)
            demos = [ds.demo(d) for d in demo] if demo else list(ds)
        except (DemoFormatError, DemoNotFoundError, ValueError) as exc:
            typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
            raise typer.Exit(code=1) from None
        typer.echo(HEADER)
        failed = 0
        for d in demos:
            try:
                if not has_observations(d):
                    typer.echo(f"{d.id:<14} {d.meta.rope_id:<8} (nothing observed to compare)")
                    continue
                doc = read_drift(d) if not recompute and drift_is_current(d) else drift_demo(d)
            except (DemoFormatError, ValueError, OSError) as exc:
                typer.secho(f"{d.id:<14} error: {exc}", fg=typer.colors.RED, err=True)
                failed += 1
                continue
            typer.echo(summary_line(d.id, d.meta.rope_id, doc["summary"]))
            if demo:
                for line in details(doc):
                    typer.echo(line)
                if plot is not None and len(demos) == 1:
                    typer.echo(f"  plot: {plot_drift(doc, plot, d.meta.fps)}")
        if failed:
            raise typer.Exit(code=1)
