"""Options and error handling shared by the CLI commands."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import typer

from jaxvib.models import DEFAULT_MODEL, MODELS, get_model
from jaxvib.params import ParameterSet, parse_assignments, read_user_file

# Options several commands share (typer reads an OptionInfo as the parameter's default).
PARAMS_OPTION = typer.Option(
    None, "--params", "-p", help="Your own complete parameter file (TOML).", dir_okay=False
)
SET_OPTION = typer.Option(
    [],
    "--set",
    "-s",
    metavar="NAME=VALUE",
    help="Override one parameter, NAME=VALUE in SI units; repeatable.",
)
MODEL_OPTION = typer.Option(
    DEFAULT_MODEL, "--model", help=f"Registered model: {', '.join(MODELS)}."
)
JSON_OPTION = typer.Option(False, "--json", help="Print one JSON object instead.")
STUDY_ARGUMENT = typer.Argument(
    None,
    help="Study file (TOML). Without one: the built-in default study (the six Table III "
    "variables, uniform over Table III's ranges).",
    dir_okay=False,
)


class UsageError(Exception):
    """Bad user input; printed as one line and exit code 2."""


def cli_errors(func):
    """Turn the library's input errors into one readable line and exit code 2 (no traceback).

    Every input error of the library (``ParameterError``, ``RuleError``,
    ``NotPositiveDefiniteError``, ``StudyError``, ``StoreError``) is a ``ValueError``, so
    catching that needs no import of the modules that define them (which import JAX)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except (UsageError, ValueError) as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(code=2) from None

    return wrapper


def load_parameters(
    model_name: str, params_file: Path | None, assignments: list[str]
) -> ParameterSet:
    """The model's reference set, or the user's file, with ``--set NAME=VALUE`` applied."""
    model = get_model(model_name)
    reference = model.reference_parameters()
    base = read_user_file(params_file, reference) if params_file else reference
    if assignments:
        base = base.replace(parse_assignments(assignments), where="--set")
    return base


def strict_json(obj):
    """``obj`` with every non-finite float (NaN, inf) as None and numpy scalars as Python
    numbers, so ``json.dumps(..., allow_nan=False)`` writes standard JSON (no ``NaN``)."""
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return strict_json(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj


def echo_json(obj) -> None:
    """Print ``obj`` as strict JSON (NaN and inf as null): the one JSON writer of the CLI."""
    import json

    sys.stdout.write(json.dumps(strict_json(obj), indent=2, allow_nan=False) + "\n")
