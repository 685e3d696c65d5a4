"""`ropetwin process`: perception + simulated playback for every demo of a dataset."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to the main app."""

    @app.command()
    def process(
        dataset: Path = typer.Argument(..., help="Dataset folder (holds dataset.json)."),
        demo: list[str] = typer.Option(
            None, "--demo", help="Only this demo id (repeatable); default: every demo."
        ),
        force: bool = typer.Option(
            False, help="Redo perception and playback even when up to date."
        ),
        device: str = typer.Option("cpu", help="Simulation device: cpu or cuda."),
        workers: int = typer.Option(
            1, help="Parallel workers (more than 1 runs through Ray on this machine)."
        ),
        address: str = typer.Option(
            None, help="Join an existing Ray cluster at this address instead (e.g. 'auto')."
        ),
        rope_version: int = typer.Option(
            None,
            "--rope-version",
            help="Play back with this stored version of the rope parameters (0 = nominal; see "
            "`ropetwin rope-versions`); default: each rope's current version.",
        ),
        reground: bool = typer.Option(
            False,
            "--reground",
            help="Re-seed the twin at each later snapshot from the rope perceived there "
            "(grasps kept), so the playback never drifts further than one macro action.",
        ),
    ) -> None:
        """Perceive each demo's snapshot and replay its teleop in the rope twin (derived/)."""
        from core.data.driver import summarize
        from core.data.errors import DemoFormatError
        from core.pipeline import process_dataset

        try:
            outcomes = process_dataset(
                dataset,
                demo_ids=demo or None,
                force=force,
                device=device,
                workers=workers,
                address=address,
                rope_version=rope_version,
                reground=reground,
            )
        except (DemoFormatError, KeyError, ValueError) as exc:  # e.g. no such rope version
            msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
            typer.secho(f"error: {msg}", fg=typer.colors.RED, err=True)
            raise typer.Exit(code=1) from None
        typer.echo(summarize(outcomes))
        if any(not o.ok for o in outcomes.values()):
            raise typer.Exit(code=1)
