"""The ``jaxvib`` command line (typer). Parsing, validation and printing only; no numerics.

Each command group lives in its own module here with a ``register(app)`` function; add a new
one by writing the module and naming it in ``COMMAND_MODULES``.
"""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    name="jaxvib",
    help="Spatial free vibration of a truck-mounted howitzer: modes, MLRF, Monte-Carlo "
    "studies and sensitivities (JAX, float64).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

COMMAND_MODULES = ("modes", "run", "sweep", "sensitivity")

for _name in COMMAND_MODULES:
    importlib.import_module(f"jaxvib.cli.{_name}").register(app)


def main() -> None:  # pragma: no cover - console entry point
    app()
