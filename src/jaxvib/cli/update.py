"""``jaxvib update``: calibrate parameters to target frequencies of MAC-matched mode families."""

import math
from typing import Annotated

import typer

from jaxvib.cli.common import (
    Assignments,
    JsonFlag,
    ModelName,
    NoProgress,
    OutDir,
    ParamsFile,
    UsageError,
    cli_errors,
    echo_result,
    load_parameters,
    model_analysis_out,
)
from jaxvib.cli.optimise import parse_bounds
from jaxvib.cli.progress import compute_and_write
from jaxvib.models import DEFAULT_MODEL, get_model


def parse_targets(items: list[str]) -> list[tuple[str, float]]:
    """``RULE=HZ`` (split at the last '='; RULE may be a preset or a rule text)."""
    out = []
    for item in items:
        rule, sep, value = item.rpartition("=")
        try:
            if not (sep and rule.strip()):
                raise ValueError
            hz = float(value)
        except ValueError:
            raise UsageError(
                f"--target {item!r}: expected RULE=HZ, e.g. mode:18=10.86 or PRESET=10.86"
            ) from None
        if not (math.isfinite(hz) and hz > 0):
            raise UsageError(
                f"--target {item!r}: the frequency must be a finite number > 0 Hz; got {hz}"
            )
        out.append((rule.strip(), hz))
    return out


def update(
    target: Annotated[
        list[str],
        typer.Option(
            "--target",
            "-t",
            help="RULE=HZ: the mode RULE (or preset) picks at the nominal "
            "design, followed by MAC, should have HZ; repeatable.",
        ),
    ] = (),
    fit: Annotated[
        list[str], typer.Option("--fit", help="Parameter or model input to calibrate; repeatable.")
    ] = (),
    bounds: Annotated[
        list[str], typer.Option("--bounds", help="NAME=LOW:HIGH (SI); default from --factor.")
    ] = (),
    factor: Annotated[
        float, typer.Option("--factor", help="Default bounds nominal/FACTOR .. FACTOR x nominal.")
    ] = 10.0,
    sigma: Annotated[
        float,
        typer.Option("--sigma", help="Relative frequency error assumed when targets <= unknowns."),
    ] = 0.01,
    each: Annotated[
        bool,
        typer.Option("--each", help="Also: for each target, every parameter (or --fit) alone."),
    ] = False,
    formulation: Annotated[
        str | None, typer.Option("--formulation", "-f", help="Model formulation.")
    ] = None,
    model_name: ModelName = DEFAULT_MODEL,
    params_file: ParamsFile = None,
    assignments: Assignments = (),
    out: OutDir = None,
    json_: JsonFlag = False,
    no_progress: NoProgress = False,
) -> None:
    """Model updating: calibrate parameters to target frequencies of mode families.

    Bounded least-squares (trust-region reflective) calibration on the exact Jacobian,
    in log-parameters; estimates, standard errors, correlations, singular values and the
    parameters the data cannot determine. --each adds the one-parameter changes.

    An update has no study of its own: by default it writes beside the run of the model's
    built-in study (DIR_analyses/update), where jaxvib report of that run finds it.

    Example: jaxvib update -t mode:18=10.86 --fit K_t --fit m_t --each
    """
    from jaxvib.analysis.updating import make_target
    from jaxvib.analysis.updating import update as run_update
    from jaxvib.report.updating import as_json, table_lines, write_outputs

    model = get_model(model_name)
    formulation = model.check_formulation(formulation or model.formulation)
    if not target:
        raise UsageError("give at least one --target RULE=HZ")
    if not fit and not each:
        raise UsageError("give --fit NAME (repeatable), or --each to scan every parameter")
    if not factor > 1:
        raise UsageError(f"--factor must be > 1; got {factor}")
    if not 0 < sigma < 1:
        raise UsageError(f"--sigma must be in (0, 1); got {sigma}")
    out = model_analysis_out(out, model, "update")
    nominal = load_parameters(model_name, params_file, assignments).as_dict()
    targets = [make_target(model, r, hz) for r, hz in parse_targets(target)]
    # an input named after its own first parameter (a block moved with its mounts) once
    names = list(dict.fromkeys(list(fit) or [*nominal, *model.inputs]))
    parsed_bounds = parse_bounds(bounds)
    single = {}

    def compute(bar):
        if each:
            single.update(_single_changes(model, nominal, targets, names, formulation, factor,
                                          bar))  # fmt: skip
        fitted = names if fit else _scanned(model, single)
        if not fitted:
            raise UsageError("no parameter moves these targets (all elasticities < 1e-3)")
        return run_update(model, nominal, fitted, targets, formulation=formulation,
                          bounds=parsed_bounds, sigma=sigma, factor=factor,
                          progress=bar)  # fmt: skip

    res, files = compute_and_write(
        "update", "evaluations", live=not no_progress, compute=compute,
        write=lambda res: write_outputs(res, out, single, model=model.name),
    )  # fmt: skip
    echo_result(
        json_, lambda: as_json(res, single, files), lambda: table_lines(res, single), files.values()
    )


def _single_changes(model, nominal, targets, names, formulation, factor, bar) -> dict:
    """``--each``: for each target, every parameter (or --fit) changed alone."""
    from jaxvib.analysis.updating import single_changes

    single = {}
    for k, t in enumerate(targets):
        bar.step(f"compiling and scanning single changes for {t.name}={t.hz:g} Hz",
                 k, len(targets))  # fmt: skip
        single[f"{t.name}={t.hz:g}"] = single_changes(
            model, nominal, t, names, formulation=formulation, factor=factor
        )
    return single


def _scanned(model, single: dict) -> list[str]:
    """A scan alone: the joint fit is over the parameters the scan found, less those a named
    input found sets too (tied to it)."""
    names = list(dict.fromkeys(c.parameter for v in single.values() for c in v))
    tied = {t for i in model.inputs.values() for t in i.targets if i.name in names}
    return [n for n in names if n not in tied]


def register(app: typer.Typer) -> None:
    app.command()(cli_errors(update))
