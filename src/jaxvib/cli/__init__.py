"""The ``jaxvib`` command line (typer). Parsing, validation and printing only; no numerics.

Each command group lives in its own module here with a ``register(app)`` function; add a new
one by writing the module and naming it in ``COMMAND_MODULES``.
"""

from __future__ import annotations

import importlib

import typer

from jaxvib._version import __version__
from jaxvib.models import DEFAULT_MODEL

app = typer.Typer(
    name="jaxvib",
    help="Spatial free vibration of rigid bodies on springs (default model: "
    f"{DEFAULT_MODEL}): modes, MLRF, Monte-Carlo studies and sensitivities (JAX, float64).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"jaxvib {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print the version."
    ),
) -> None:
    """Spatial free vibration: modes, MLRF, Monte-Carlo studies and sensitivities."""


COMMAND_MODULES = (
    "modes",
    "run",
    "sweep",
    "sensitivity",
    "reliability",
    "analyse",
    "optimise",
    "update",
)

for _name in COMMAND_MODULES:
    importlib.import_module(f"jaxvib.cli.{_name}").register(app)


def main() -> None:  # pragma: no cover - console entry point
    app()
