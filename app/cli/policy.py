"""`ropetwin` subcommands for core.policy."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this module's subcommands to the main app."""
