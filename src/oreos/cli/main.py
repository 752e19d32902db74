"""The ``oreos`` command line: one sub-command a stage of the pipeline."""

from __future__ import annotations

import typer

from oreos import __version__

app = typer.Typer(
    name="oreos",
    help="Oriented LiDAR place recognition and 3-DoF metric global localization.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"oreos {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """oreos: scan file -> points -> range image -> descriptors -> map -> pose."""
