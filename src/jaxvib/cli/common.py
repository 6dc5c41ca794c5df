"""Options, input checks, output paths, printing and error handling shared by the CLI
commands: each written once here, used by every command that has it."""

import contextlib
import functools
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Annotated

import typer

from jaxvib.models import DEFAULT_MODEL, MODELS, get_model
from jaxvib.params import ParameterSet, parse_assignments, read_user_file

# Parameter types several commands share: ``name: ParamsFile = None`` declares the option,
# and the plain Python default is what a call of the command as a function gets.
ParamsFile = Annotated[
    Path | None,
    typer.Option("--params", "-p", help="Your own complete parameter file (TOML).", dir_okay=False),
]
Assignments = Annotated[
    list[str],
    typer.Option(
        "--set",
        "-s",
        metavar="NAME=VALUE",
        help="Override one parameter, NAME=VALUE in SI units; repeatable.",
    ),
]
ModelName = Annotated[str, typer.Option("--model", help=f"Registered model: {', '.join(MODELS)}.")]
JsonFlag = Annotated[bool, typer.Option("--json", help="Print one JSON object instead.")]
NoProgress = Annotated[
    bool,
    typer.Option(
        "--no-progress",
        help="No live progress line on a terminal (the final line on stderr stays).",
    ),
]
WaitTimeout = Annotated[
    float,
    typer.Option(
        "--wait-timeout",
        help="With --wait: give up after this many seconds (at most 604800, a week).",
    ),
]
WAIT_TIMEOUT_S = 3600.0  # store.lock.WAIT_DEFAULT_S, spelled out: --help imports no store (tested)
OutDir = Annotated[
    Path | None,
    typer.Option(
        "--out",
        "-o",
        help="Output directory (default: DIR_analyses/COMMAND beside the study's run "
        "directory DIR, never inside it). Missing folders are created.",
    ),
]
RunDir = Annotated[Path, typer.Argument(help="A results directory written by jaxvib run.")]
Confidence = Annotated[float, typer.Option("--confidence", help="CI level.")]
TableFormat = Annotated[str, typer.Option("--format", help="Table format: parquet or csv.")]
FORMULATION_HELP = (
    "One of the model's formulations (default: the model's own), or 'both' (every one). "
    "The formulations are described in docs/model.md (`jaxvib docs` prints where)."
)
FormulationOrBoth = Annotated[
    str | None,
    typer.Option("--formulation", "-f", help=FORMULATION_HELP + " Default: the model's."),
]
RuleOrPreset = Annotated[
    str | None,
    typer.Option("--rule", "-r", help="MLRF rule or preset name (default: the model's preset)."),
]
StudyFile = Annotated[
    Path | None,
    typer.Argument(
        help="Study file (TOML). Without one: the built-in study of the default model "
        f"({DEFAULT_MODEL}).",
        dir_okay=False,
    ),
]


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


def check_minimums(*checks: tuple[str, int, int]) -> None:
    """Refuse (UsageError) the first ``(flag, value, low)`` whose value is below ``low``."""
    for flag, value, low in checks:
        if value < low:
            raise UsageError(f"{flag} must be >= {low}; got {value}")


def check_confidence(confidence: float, flag: str = "--confidence") -> None:
    """Refuse (UsageError) an interval level outside (0, 1) (NaN fails the test too)."""
    if not 0.0 < confidence < 1.0:
        raise UsageError(f"{flag} must be in (0, 1); got {confidence}")


def check_positive(value: float | None, flag: str) -> None:
    """Refuse (UsageError) a given value that is not > 0 (None passes: not given)."""
    if value is not None and not value > 0:
        raise UsageError(f"{flag} must be > 0; got {value}")


def check_wait_timeout(seconds: float) -> None:
    """Refuse (UsageError) a ``--wait-timeout`` outside [0, a week]: every wait is bounded."""
    from jaxvib.store.lock import WAIT_MAX_S

    if not (math.isfinite(seconds) and 0 <= seconds <= WAIT_MAX_S):
        raise UsageError(f"--wait-timeout must be in [0, {WAIT_MAX_S:.0f}] s; got {seconds}")


def check_table_format(fmt: str) -> None:
    """Refuse (UsageError) a ``--format`` other than parquet or csv."""
    if fmt not in ("parquet", "csv"):
        raise UsageError(f"--format must be parquet or csv; got {fmt!r}")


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
    sys.stdout.write(json.dumps(strict_json(obj), indent=2, allow_nan=False) + "\n")


def echo_warnings(lines: Iterable[str], prefix: str = "") -> None:
    """Each line on stderr as ``warning: <prefix><line>``: the CLI's one warning format."""
    for line in lines:
        typer.echo(f"warning: {prefix}{line}", err=True)


def echo_lines(lines: Iterable[str], *, wrote: Iterable[str] = ()) -> None:
    """A command's text answer: its lines, then ``wrote A, B`` where it wrote files."""
    for line in lines:
        typer.echo(line)
    written = [str(path) for path in wrote]
    if written:
        typer.echo(f"wrote {', '.join(written)}")


def echo_result(
    json_: bool,
    as_json: Callable[[], dict],
    lines: Callable[[], Iterable[str]],
    wrote: Iterable[str] = (),
) -> None:
    """A command's answer in the form asked: the JSON object alone on stdout (``--json``),
    or its text lines and what it wrote. Both are built only when asked for."""
    if json_:
        echo_json(as_json())
    else:
        echo_lines(lines(), wrote=wrote)


def echo_study(study, what: str, scope: str) -> None:
    """``study SOURCE: WHAT over INPUT, INPUT, SCOPE`` on stderr: the line a study command
    starts with, saying what it computes over which inputs and at what cost."""
    names = ", ".join(study.varied_names)
    typer.echo(f"study {study.source}: {what} over {names}, {scope}", err=True)


@contextlib.contextmanager
def writing_to(folder: Path):
    """An OS error while the body writes under ``folder`` (full disk, permissions, a folder
    that vanished) as one UsageError naming the folder, not a traceback."""
    try:
        yield
    except OSError as exc:
        raise UsageError(f"{folder}: {exc}") from None


def check_output_path(
    path: Path | str,
    what: str,
    *,
    directory: bool = False,
    suffixes: tuple[str, ...] = (),
) -> Path:
    """Refuse (UsageError) an output path that the command could not write, before any work.

    The one rule for every output of the CLI: ``what`` names the option (``--out``) in the
    message. A file (``directory=False``) must not be an existing directory or a non-regular
    file and must end in one of ``suffixes`` when given (``--hist DIR`` would otherwise make
    matplotlib write ``DIR.png``); a directory must not be an existing non-directory. Missing
    parent folders are no error for either: the writer creates them (``mkdir -p``), below the
    nearest existing ancestor, which must be a directory this process can write in. That is
    probed by creating and removing a file there: as root, permission bits say nothing, and
    only a real write tells ``/proc`` or a read-only mount from a usable folder. Nothing is
    left behind, so a refusal of a later option loses nothing.
    """
    path = Path(path)
    if directory:
        if path.exists() and not path.is_dir():
            raise UsageError(f"{what} {path}: exists and is not a directory")
        folder = path
    else:
        if path.is_dir():
            raise UsageError(f"{what} {path}: is a directory; give a file name")
        if path.exists() and not path.is_file():
            raise UsageError(f"{what} {path}: exists and is not a regular file")
        if suffixes and path.suffix.lower() not in suffixes:
            raise UsageError(f"{what} {path}: use a {' or '.join(suffixes)} file name")
        folder = path.parent
    probe_in = _nearest_existing(folder)
    if not probe_in.is_dir():
        raise UsageError(f"{what} {path}: cannot create it, {probe_in} is not a directory")
    _probe_writable(probe_in, what, path)
    return path


def make_parents(path: Path) -> Path:
    """Create the missing parent folders of output file ``path`` (checked writable by
    :func:`check_output_path`), for a writer that does not create them itself."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return Path(path)


def _nearest_existing(folder: Path) -> Path:
    """``folder`` or its nearest ancestor that exists (``.`` for a relative path's top)."""
    probe = Path(folder)
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    return probe


def analysis_out(out: Path | None, study, command: str) -> Path:
    """``--out`` if given, else ``DIR_analyses/<command>`` beside ``study``'s run directory
    (:func:`jaxvib.store.layout.analysis_dir`); checked writable before any work."""
    return run_analysis_out(out, Path(study.output_dir), command)


def run_analysis_out(out: Path | None, run_dir: Path, command: str) -> Path:
    """:func:`analysis_out` beside the run directory ``run_dir`` itself (an analysis of a
    finished run's rows), never inside it: a run directory holds only what the store writes."""
    from jaxvib.store.layout import analysis_dir

    path = out if out is not None else analysis_dir(Path(run_dir), command)
    return check_output_path(path, "--out", directory=True)


def model_analysis_out(out: Path | None, model, command: str) -> Path:
    """:func:`analysis_out` for a command that takes only ``--model``: the output sits beside
    the run of the model's built-in study, where ``jaxvib report`` of that run finds it."""
    if out is not None:
        return check_output_path(out, "--out", directory=True)
    from jaxvib.study import default_study

    if not model.default_study_text():
        raise UsageError(f"model {model.name!r} has no built-in study to write beside; give --out")
    return analysis_out(None, default_study(model.name), command)


def _probe_writable(folder: Path, what: str, path: Path) -> None:
    try:
        fd, name = tempfile.mkstemp(prefix=".jaxvib-write-check-", dir=folder)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise UsageError(f"{what} {path}: cannot write in {folder} ({reason})") from None
    os.close(fd)
    os.unlink(name)


def check_positive_finite(value: float | None, what: str, unit: str = "") -> None:
    """Refuse (UsageError) a value that is not a finite number > 0 (None passes: not given).
    ``not value > 0`` alone lets NaN through comparisons written the other way round, and
    ``inf`` is no threshold."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise UsageError(
            f"{what} must be a finite number > 0{' ' + unit if unit else ''}; got {value}"
        )
