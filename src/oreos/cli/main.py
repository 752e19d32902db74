"""The ``oreos`` command line: one sub-command a stage of the pipeline.

Each sub-command lives in its own module of this package and exposes
``register(app)``; add a module's name to ``_COMMANDS`` to wire it in.
"""

from __future__ import annotations

import importlib

import typer

from oreos import __version__
from oreos.cli.common import tidy_help

tidy_help()

app = typer.Typer(
    name="oreos",
    help="Oriented LiDAR place recognition and 3-DoF metric global localization.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},  # inherited by every sub-command
)

_COMMANDS: tuple[str, ...] = (
    # in the order of the pipeline
    "demo",
    "project",
    "simulate",
    "train",
    "build_map",
    "map",
    "localize",
    "poses",
    "sensor",
    "serve",
    "evaluate",
    "benchmark",
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"oreos {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """oreos: scan file -> points -> range image -> descriptors -> map -> pose."""


for _name in _COMMANDS:
    importlib.import_module(f"oreos.cli.{_name}").register(app)

if __name__ == "__main__":  # python -m oreos.cli.main: the same as the oreos command, not a silent no-op
    app()
