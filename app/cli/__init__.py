"""The `ropetwin` console script: one Typer app; each capability registers its subcommands.

Heavy libraries (warp, newton, torch, open3d, viser) are imported inside the commands so that
`ropetwin --help` stays instant.
"""

from __future__ import annotations

import typer

from app.cli import data, fidelity, perception, pipeline, policy, serve, sim, synth

app = typer.Typer(
    name="ropetwin",
    help="Digital-twin inspector and annotation tool for bimanual rope-manipulation datasets.",
    no_args_is_help=True,
    add_completion=False,
)

for _module in (sim, data, synth, perception, pipeline, fidelity, policy, serve):
    _module.register(app)


@app.command()
def version() -> None:
    """Print the ropetwin version and the versions of the libraries it is built on."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as pkg_version

    for name in ("ropetwin", "newton", "warp-lang", "viser", "torch", "open3d"):
        try:
            typer.echo(f"{name} {pkg_version(name)}")
        except PackageNotFoundError:
            typer.echo(f"{name} (not installed)")


def main() -> None:
    """Entry point of the `ropetwin` console script."""
    app()
