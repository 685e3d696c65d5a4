"""`ropetwin` subcommands for core.perception: perceive one snapshot, or every demo."""

from __future__ import annotations

from pathlib import Path

import typer

_SEGMENTERS = "auto | plane | mask | sam2"


def _fail(exc: Exception) -> None:
    typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code=1)


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to the main app."""

    @app.command("perceive")
    def perceive_cmd(
        snapshot: Path = typer.Argument(
            ..., help="Snapshot folder (cameras.json + <cam>/rgb.png, depth.png, mask.png?)."
        ),
        out: Path = typer.Option(..., "--out", "-o", help="Where to write the result JSON."),
        particles: int = typer.Option(
            100, "--particles", "-n", help="Number of particles (arc-length resampled)."
        ),
        segmenter: str = typer.Option(
            "auto",
            "--segmenter",
            help=f"Rope segmentation: {_SEGMENTERS}. auto = mask.png when every view has "
            "one, else plane (points off the table plane, refined by colour).",
        ),
        sam2_checkpoint: Path | None = typer.Option(
            None, "--sam2-checkpoint", help="Local SAM2 checkpoint (.pt) for --segmenter sam2."
        ),
        no_cloud: bool = typer.Option(
            False, "--no-cloud", help="Leave the fused point cloud out of the JSON (smaller)."
        ),
    ) -> None:
        """Snapshot -> ordered rope particles with crossings (over/under) as JSON."""
        from core.data.errors import DemoFormatError
        from core.perception import PerceptionError, perceive

        try:
            res = perceive(
                snapshot,
                n_particles=particles,
                segmenter=segmenter,
                sam2_checkpoint=sam2_checkpoint,
            )
        except (PerceptionError, DemoFormatError) as exc:
            _fail(exc)
        res.to_json(out, include_cloud=not no_cloud)
        d = res.diagnostics
        typer.echo(
            f"{out}: {len(res.particles)} particles, rope {d.info['rope_length_m']:.3f} m, "
            f"{len(res.crossings)} crossing(s), {d.timings_ms['total']:.0f} ms"
        )
        for c in res.crossings:
            typer.echo(
                f"  crossing s_over={c.s_over:.3f} s_under={c.s_under:.3f} "
                f"confidence={c.confidence:.2f}"
            )
        for w in d.warnings:
            typer.secho(f"  warning: {w}", fg=typer.colors.YELLOW)

    @app.command("perceive-all")
    def perceive_all_cmd(
        dataset: Path = typer.Argument(..., help="Dataset folder (with dataset.json)."),
        workers: int | None = typer.Option(
            None, "--workers", "-w", help="Parallel workers (1 = in this process; default: cores)."
        ),
        particles: int = typer.Option(100, "--particles", "-n", help="Number of particles."),
        segmenter: str = typer.Option("auto", "--segmenter", help=f"Segmentation: {_SEGMENTERS}."),
        sam2_checkpoint: Path | None = typer.Option(
            None, "--sam2-checkpoint", help="Local SAM2 checkpoint for --segmenter sam2."
        ),
        address: str | None = typer.Option(
            None, "--address", help="Join a Ray cluster (e.g. auto or ray://host:10001)."
        ),
    ) -> None:
        """Perceive every demo's snapshot, writing demos/<id>/derived/perception.json."""
        from functools import partial

        from core.data.driver import run_over_demos, summarize
        from core.data.errors import DemoFormatError
        from core.perception.pipeline import perceive_demo

        fn = partial(
            perceive_demo,
            n_particles=particles,
            segmenter=segmenter,
            sam2_checkpoint=str(sam2_checkpoint) if sam2_checkpoint else None,
        )
        try:
            outcomes = run_over_demos(
                dataset, fn, workers=workers, address=address, desc="perceive"
            )
        except DemoFormatError as exc:
            _fail(exc)
        typer.echo(summarize(outcomes))
        n_warn = sum(len(o.result["warnings"]) for o in outcomes.values() if o.ok)
        if n_warn:
            typer.echo(f"{n_warn} warning(s) in total; see each demo's derived/perception.json")
        if any(not o.ok for o in outcomes.values()):
            raise typer.Exit(code=1)
