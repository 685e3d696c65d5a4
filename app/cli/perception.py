"""`ropetwin` subcommands for core.perception."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to the main app."""
