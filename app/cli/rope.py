"""`ropetwin fit-rope` and `ropetwin rope-versions`: fit a rope's twin parameters to what its
demos observed, and list or switch the stored parameter versions (core.fidelity.rope_fit)."""

from __future__ import annotations

from pathlib import Path

import typer

PARAM_KEYS = ("bend_stiffness", "twist_stiffness", "damping", "friction", "mass_per_m")


def _fail(exc: Exception) -> typer.Exit:
    msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
    typer.secho(f"error: {msg}", fg=typer.colors.RED, err=True)
    return typer.Exit(code=1)


def _mm(v: float | None) -> str:
    return "-" if v is None else f"{1000 * v:.1f}"


def summary_lines(report: dict) -> list[str]:
    """The fit's parameters and held-out scores as text."""
    lines = [f"{'parameter':<16} {'before':>10} {'fitted':>10} {'true':>10}"]
    truth = report.get("true_params") or {}
    for k in report["trace"]["keys"]:
        t = f"{truth[k]:.3g}" if k in truth else "-"
        lines.append(
            f"{k:<16} {report['params_before'][k]:>10.3g} {report['params_after'][k]:>10.3g} "
            f"{t:>10}"
        )
    for demo_id, why in (report.get("skipped_demos") or {}).items():
        lines.append(f"not fitted on {demo_id}: {why}")
    lines.append(
        f"objective {report['objective_before']:.3f} -> {report['objective_after']:.3f} "
        f"({report['trace']['evaluations']} candidates, {report['trace']['seconds']:.0f} s)"
    )
    partial = report.get("held_out_partial_starts") or {}
    if partial:
        lines.append(f"held out, starting from a rope perceived in part: {', '.join(partial)}")
    s = report["summary"]
    if s:
        lines.append(
            f"held-out ({len(report['held_out'])} demos)  first-macro truth  truth mean  "
            "snapshot  chamfer  tracking  mask IoU"
        )
        for v, row in s.items():
            iou = "-" if row["mask_iou"] is None else f"{row['mask_iou']:.3f}"
            lines.append(
                f"  {v:<9} {_mm(row['first_macro_truth_m']):>16} mm {_mm(row['truth_mean_m']):>7} "
                f"{_mm(row['snapshot_mean_m']):>9} {_mm(row['chamfer_m']):>8} "
                f"{_mm(row['tracking_m']):>9} {iou:>9}"
            )
    return lines


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to the main app."""

    @app.command("fit-rope")
    def fit_rope_cmd(
        dataset: Path = typer.Argument(..., help="Dataset folder (processed: derived/ exists)."),
        rope: str = typer.Option(..., "--rope", help="Rope id to fit (a key of dataset.json)."),
        demo: list[str] = typer.Option(
            None, "--demo", help="Fit on this demo (repeatable); default: the rope's train demos."
        ),
        eval_demo: list[str] = typer.Option(
            None,
            "--eval-demo",
            help="Score the fit on this demo (repeatable); default: the rope's val/test demos.",
        ),
        budget: int = typer.Option(
            37, help="Candidate parameter sets to simulate in all (the start included)."
        ),
        popsize: int = typer.Option(
            6, help="Candidates per CMA-ES generation (one batched simulation of all demos)."
        ),
        frame_step: int = typer.Option(
            3, help="Compare every k-th wrist-camera frame (1 = all; more is faster)."
        ),
        seed: int = typer.Option(1, help="Seed of the search."),
        device: str = typer.Option("cpu", help="Simulation device: cpu or cuda (GPU worlds)."),
        dry_run: bool = typer.Option(
            False, "--dry-run", help="Fit and print, but store no version and no report."
        ),
        keep_current: bool = typer.Option(
            False, "--keep-current", help="Store the fitted version without making it current."
        ),
    ) -> None:
        """Fit the twin's rope parameters (bend and twist stiffness, damping, friction, mass per
        metre) to the demos' wrist-camera pixels and later snapshots with CMA-ES, score nominal
        vs fitted vs re-grounded twins on held-out demos, and store the result as the rope's new
        parameter version with a report (ropes/<rope>/fits/<time>/report.json + .png)."""
        from tqdm import tqdm

        from core.data.errors import DemoFormatError
        from core.data.store import Dataset
        from core.fidelity.rope_fit import fit_rope
        from core.fidelity.sysid import FitConfig

        bar = None

        def progress(done: int, total: int, trace) -> None:
            nonlocal bar
            if bar is None:
                bar = tqdm(total=total, desc=f"fit {rope}", unit="cand")
            bar.n = min(done, total)
            bar.set_postfix(best=f"{trace.best_f:.3f}")
            bar.refresh()

        try:
            ds = Dataset.open(dataset)
            cfg = FitConfig(
                budget=budget, popsize=popsize, frame_step=frame_step, seed=seed, device=device
            )
            out = fit_rope(
                ds,
                rope,
                demo or None,
                eval_demo or None,
                cfg,
                progress=progress,
                save=not dry_run,
                make_current=not keep_current,
            )
        except (DemoFormatError, KeyError, ValueError) as exc:
            raise _fail(exc) from None
        finally:
            if bar is not None:
                bar.close()
        for line in summary_lines(out.report):
            typer.echo(line)
        if out.version is not None:
            state = "stored" if keep_current else "now current"
            typer.echo(f"rope {rope}: version {out.version} {state}; report {out.report_path}")

    @app.command("rope-versions")
    def rope_versions_cmd(
        dataset: Path = typer.Argument(..., help="Dataset folder."),
        rope: str = typer.Option(None, "--rope", help="Only this rope; default: every rope."),
        set_current: int = typer.Option(
            None, "--set", help="With --rope: make this version current (0 = nominal)."
        ),
    ) -> None:
        """List each rope's parameter versions (* = current), or switch the current one."""
        from core.data.errors import DemoFormatError
        from core.data.store import Dataset

        try:
            ds = Dataset.open(dataset)
            ropes = [rope] if rope else sorted(ds.ropes)
            if set_current is not None:
                if not rope:
                    raise ValueError("--set needs --rope")
                ds.set_rope_version(rope, set_current)
            for r in ropes:
                current = ds.rope_version(r)
                for v in ds.rope_versions(r):
                    mark = "*" if v.number == current else " "
                    vals = " ".join(f"{k}={getattr(v.params, k):.3g}" for k in PARAM_KEYS)
                    typer.echo(f"{mark} {r} v{v.number} {v.source:<9} {v.time:<24} {vals}")
        except (DemoFormatError, KeyError, ValueError) as exc:
            raise _fail(exc) from None
