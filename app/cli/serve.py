"""`ropetwin serve` (the inspector: viser + REST in one process) and `ropetwin record`."""

from __future__ import annotations

import os
from pathlib import Path

import typer

DEFAULT_DATASET = Path("sessions/sample")
STOP_GRACE_S = 25.0  # after Ctrl-C: longer than this and the stacks are printed, exit 1


def ensure_sample(path: Path) -> None:
    """Create the sample dataset (core.synth preset "sample") when missing; process what is not.

    Processing (perception + playback, core.pipeline) skips demos whose results are current.
    """
    if not (path / "dataset.json").exists():
        from core.synth.generate import generate_dataset

        typer.echo(f"{path} is missing: generating the sample dataset (a few minutes, once)")
        generate_dataset(path, preset="sample", workers=os.cpu_count() or 1)
    demos = sorted((path / "demos").glob("*/meta.json"))
    todo = [m.parent.name for m in demos if not (m.parent / "derived" / "playback.npz").exists()]
    if todo:
        from core.pipeline import process_dataset

        typer.echo(f"processing {len(todo)} demo(s) of {path} (perception + playback)")
        process_dataset(path, demo_ids=todo)


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to the main app."""

    @app.command()
    def serve(
        dataset: Path = typer.Argument(
            None, help="Dataset folder (default sessions/sample, generated when missing)."
        ),
        host: str = typer.Option(
            "127.0.0.1", help="Interface to bind; anything but loopback needs --token."
        ),
        port: int = typer.Option(8080, help="viser port (moves to the next free one if taken)."),
        api_port: int = typer.Option(8081, help="REST API port (FastAPI, docs at /docs)."),
        token: str = typer.Option(
            None,
            help="Token for writes (REST Bearer header; browser tabs enter it under 'Write "
            "token'). Required off loopback; 'generate' makes a random one and prints it.",
        ),
        export_root: Path = typer.Option(
            None, help="Folder REST exports may write into (default: exports/ beside DATASET)."
        ),
    ) -> None:
        """Open the inspector in the browser: fix skeletons, scrub playback, compare, export."""
        import faulthandler
        import signal
        import threading

        from app.launch import launch, write_token

        path = dataset or DEFAULT_DATASET
        if dataset is None:
            ensure_sample(path)
        if not (path / "dataset.json").exists():
            raise typer.BadParameter(
                f"{path / 'dataset.json'}: no dataset here", param_hint="DATASET"
            )
        try:
            token = write_token(host, token)
        except ValueError as exc:
            typer.echo(f"Error: {exc}", err=True)
            raise typer.Exit(2) from None
        stop = threading.Event()

        def on_signal(*_: object) -> None:
            stop.set()
            signal.signal(signal.SIGINT, signal.SIG_DFL)  # a second Ctrl-C ends it at once

        # Before anything starts: a Ctrl-C at any moment (even while the URLs are printed)
        # stops the servers cleanly; as an exception it could skip the stop and hang the exit.
        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        running = launch(
            path, host=host, port=port, api_port=api_port, token=token, export_root=export_root
        )
        try:
            typer.echo(f"inspector (viser): {running.viser_url}")
            api = running.api_url
            typer.echo(f"REST API:          {api}/api  (OpenAPI {api}/docs)")
            if running.token:
                typer.echo(
                    f"write token:       {running.token}  (REST: Authorization: Bearer <token>; "
                    "browser: 'Write token' field)"
                )
            typer.echo("Ctrl-C to stop")
            while not stop.wait(0.5):
                pass
        finally:
            typer.echo("stopping ...")
            # Stopping is bounded (uvicorn 10 s, viser ~6 s); should it or the interpreter's exit
            # ever hang, print every thread's stack and exit with 1 instead of hanging.
            faulthandler.dump_traceback_later(STOP_GRACE_S, exit=True)
            running.stop()

    @app.command()
    def record(
        demo: str = typer.Argument(..., help="Demo id, or a demo folder path."),
        out: Path = typer.Option(Path("demo.rrd"), "--out", help="Output .rrd file."),
        dataset: Path = typer.Option(DEFAULT_DATASET, help="Dataset folder holding the demo."),
    ) -> None:
        """Write a Rerun recording of a demo: cloud, skeleton, rope, grippers, chunks at 30 Hz."""
        from app.ui.recording import record_demo
        from core.data.errors import DemoFormatError
        from core.data.store import Dataset

        p = Path(demo)
        try:
            if (p / "meta.json").exists():
                ds = Dataset.open(p.parent.parent)
                demo_obj = ds.demo(p.name)
            else:
                ds = Dataset.open(dataset)
                demo_obj = ds.demo(demo)
            written = record_demo(demo_obj, out)
        except (DemoFormatError, LookupError, ValueError) as exc:
            typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
            raise typer.Exit(code=1) from None
        typer.echo(f"wrote {written}")
