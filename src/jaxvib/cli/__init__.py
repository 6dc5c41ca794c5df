"""The ``jaxvib`` command line (typer). Parsing, validation and printing only; no numerics.

Each command is a module-level function (its options declared with ``Annotated``, so it can
also be called as a plain function), and its module's ``register(app)`` puts it on the app; add
a command by writing the function, registering it there, and naming a new module in
``COMMAND_MODULES``. A command imports its heavy modules (JAX, pandas, the evaluators) inside
its body, so ``--help``, ``--version`` and the small commands start without them; every
command not named in ``NOT_CONFIGURED_HERE`` runs after :func:`jaxvib.jaxsetup.configure`
(float64, CPU devices, compile cache). Called as a plain function, a command raises the
library's errors (``UsageError``, ``ValueError``) where the app prints one ``error:`` line.
The command modules leave out ``from __future__ import annotations``: typer would then
evaluate every option's annotation from its text on each start.
"""

import functools
import importlib
import inspect
import os
import warnings
from typing import Annotated

import typer

from jaxvib._version import __version__
from jaxvib.jaxsetup import ENV_NO_CACHE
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
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version."
        ),
    ] = False,
    no_compile_cache: Annotated[
        bool,
        typer.Option(
            "--no-compile-cache",
            help=f"Neither read nor write the persistent compilation cache (as {ENV_NO_CACHE}=1).",
        ),
    ] = False,
) -> None:
    """Spatial free vibration: modes, MLRF, Monte-Carlo studies and sensitivities."""
    if no_compile_cache:
        os.environ[ENV_NO_CACHE] = "1"  # so that pool and local Dask workers see it too


COMMAND_MODULES = (
    "modes",
    "run",
    "sweep",
    "sensitivity",
    "gradient",
    "reliability",
    "analyse",
    "optimise",
    "update",
    "cache",
    "verify",
)
# commands not configured here: those that compute nothing with JAX leave it alone,
# ``run``'s entry point (run_study) configures it after the study file is read, so a bad
# study is refused before JAX loads, and ``verify`` configures it without the compile cache
NOT_CONFIGURED_HERE = frozenset({"params", "summary", "cache", "docs", "run", "verify"})


def _configured(callback):
    """``callback`` run after jaxvib's JAX configuration (a bad setting: one line, rc 2)."""

    @functools.wraps(callback)
    def wrapper(*args, **kwargs):
        from jaxvib.jaxsetup import configure, load_lapack_pointers

        load_lapack_pointers()
        try:
            configure()
        except ValueError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(code=2) from None
        return callback(*args, **kwargs)

    return wrapper


def reflow(text: str | None) -> str | None:
    """A docstring as typer should show it: each paragraph (blank-line separated) one line, so
    rich wraps it to the terminal. typer keeps a docstring's line breaks, so a text wrapped
    for the source at 92 columns broke mid-sentence at every other width. A line that starts
    a list item (``- ``) or is indented keeps its own line."""
    if text is None:
        return None
    paragraphs = []
    for block in inspect.cleandoc(text).split("\n\n"):
        lines: list[str] = []
        for line in block.splitlines():
            if lines and not line.startswith(("- ", " ")):
                lines[-1] += " " + line.strip()
            else:
                lines.append(line.rstrip())
        paragraphs.append("\n".join(lines))
    return "\n\n".join(paragraphs)


def _reflow_help(typer_app: typer.Typer) -> None:
    """:func:`reflow` the help of every command of ``typer_app`` and of its groups."""
    typer_app.info.help = reflow(typer_app.info.help)
    for info in typer_app.registered_commands:
        info.help = reflow(info.help or inspect.getdoc(info.callback))
    for group in typer_app.registered_groups:
        _reflow_help(group.typer_instance)


for _name in COMMAND_MODULES:
    importlib.import_module(f"jaxvib.cli.{_name}").register(app)
for _info in app.registered_commands:
    _command = _info.name or _info.callback.__name__.replace("_", "-")
    if _command not in NOT_CONFIGURED_HERE:
        _info.callback = _configured(_info.callback)
_reflow_help(app)


def one_line_warning(message, category, filename, lineno, line=None) -> str:
    """A warning as the CLI prints it: ``warning: <text>`` on one line, without the source
    path and line Python's own format adds (a user reads the message, not jaxvib's code)."""
    text = " ".join(str(message).split())
    return f"warning: {text}\n"


def main() -> None:  # pragma: no cover - console entry point (tests run it as python -m jaxvib)
    warnings.formatwarning = one_line_warning
    app()
