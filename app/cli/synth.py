"""`ropetwin` subcommands for core.synth: generate the synthetic teleoperation dataset."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to the main app."""

    @app.command("synth")
    def synth_cmd(
        out: Path = typer.Argument(..., help="Dataset folder to write (created if missing)."),
        preset: str = typer.Option(
            "sample",
            "--preset",
            help="'sample': 8 demos over the 4 ropes (a few minutes); 'paper': 96 demos, "
            "64 train / 15 val / 17 test with the test split all on the stiffest rope_d.",
        ),
        workers: int | None = typer.Option(
            None,
            "--workers",
            "-j",
            min=1,
            help="Processes generating demos in parallel (default: one per CPU core).",
        ),
        seed: int = typer.Option(
            0, "--seed", help="Dataset seed; the same seed gives the same data."
        ),
        n_demos: int | None = typer.Option(
            None, "--demos", min=1, help="Make only the first N demos of the preset's plan."
        ),
        overwrite: bool = typer.Option(
            False, "--overwrite", help="Regenerate demos that already exist (default: keep them)."
        ),
        wrist_size: str | None = typer.Option(
            None, "--wrist-size", help="Wrist-camera stream size WxH (default 224x224)."
        ),
        world_bending: str = typer.Option(
            "solver",
            "--world-bending",
            help="'solver': the world's cable takes EI / segment as its joint stiffness, as "
            "Newton documents it, and bends ~1e-4 as much as its parameters say; 'calibrated': "
            "scaled so that it bends as they say (benchmarks/bend_parity_bench.py).",
        ),
    ) -> None:
        """Generate a synthetic dataset: knots settled in the world sim, 4-view RGB-D snapshots,
        a scripted bimanual operator (100 Hz, resampled to 30 Hz), wrist RGB, ground truth."""
        from core.synth.generate import PRESETS, generate_dataset

        if preset not in PRESETS:
            raise typer.BadParameter(f"unknown preset {preset!r}; choose {', '.join(PRESETS)}")
        from core.synth.world_rope import BENDING_MODES

        if world_bending not in BENDING_MODES:
            choices = ", ".join(BENDING_MODES)
            raise typer.BadParameter(f"unknown --world-bending {world_bending!r}; choose {choices}")
        overrides = {"world_bending": world_bending}
        if wrist_size is not None:
            try:
                w, h = (int(v) for v in wrist_size.lower().split("x"))
                if w < 16 or h < 16:
                    raise ValueError
            except ValueError:
                msg = f"--wrist-size must be WxH (>= 16), got {wrist_size!r}"
                raise typer.BadParameter(msg) from None
            overrides["wrist_size"] = (w, h)
        if workers is None:
            import os

            workers = os.cpu_count() or 1
        made: list[dict] = []
        try:
            ds = generate_dataset(
                out,
                preset,
                workers=workers,
                seed=seed,
                overwrite=overwrite,
                n_demos=n_demos,
                on_demo=made.append,
                **overrides,
            )
        except (RuntimeError, ValueError, OSError) as exc:
            typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
            raise typer.Exit(code=1) from None
        splits = ", ".join(f"{k} {len(v)}" for k, v in sorted(ds.splits.items()))
        typer.echo(f"{ds.path}: {len(ds)} demos ({splits}); {len(made)} generated now")
