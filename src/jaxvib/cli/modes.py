"""``jaxvib modes``, ``jaxvib params`` and ``jaxvib docs``: one design's modes and MLRF, the
parameter listing, and where the documentation those listings cite is installed."""

from pathlib import Path
from typing import Annotated

import typer

from jaxvib.cli.common import (
    Assignments,
    FormulationOrBoth,
    JsonFlag,
    ModelName,
    ParamsFile,
    UsageError,
    cli_errors,
    echo_json,
    load_parameters,
)
from jaxvib.models import DEFAULT_MODEL, get_model

RULE_HELP = (
    "MLRF selection rule: a preset name of the model, or lowest | mode:N | "
    "share:TARGETS>=X | mac:RULE (default: the model's default preset; `jaxvib docs`)."
)


def _mode_rows(model, report, top: int) -> list[dict]:
    import numpy as np  # lazy: numpy is most of the start-up of --help and the small commands

    rows = []
    for j, f in enumerate(report.frequencies_hz):
        shares = report.body_shares[:, j]
        order = np.argsort(-shares)[:top]
        rows.append(
            {
                "mode": j + 1,
                "frequency_hz": float(f),
                "label": report.labels[j],
                "top_body_shares": {model.bodies[i]: round(float(shares[i]), 4) for i in order},
            }
        )
    return rows


def _as_json(model, report, top: int) -> dict:
    return {
        "model": model.name,
        "formulation": report.formulation,
        "frequencies_hz": [float(f) for f in report.frequencies_hz],
        "labels": list(report.labels),
        "mlrf_hz": report.mlrf_hz,
        "mlrf_mode": report.mlrf_mode + 1,
        "mlrf_label": report.mlrf_label,
        "rule": report.rule,
        "rule_name": report.rule_name,
        "status": report.status,
        "mlrf_frame_share": report.frame_share,
        "mlrf_gap": report.gap,
        "mlrf_cluster": report.cluster_size,
        "mlrf_mac": report.mac,
        "mlrf_mac_margin": report.mac_margin,
        "mlrf_dominance": report.dominance,
        "mlrf_runner_up_hz": report.runner_up_hz,
        "mlrf_runner_up_share": report.runner_up_share,
        "mlrf_participation": report.participation,
        "modes": _mode_rows(model, report, top),
    }


def _print_table(model, report, top: int) -> None:
    import numpy as np  # lazy: see _mode_rows

    typer.echo(f"{model.name}, formulation '{report.formulation}': {model.n_dof} modes")
    typer.echo(f"{'mode':>4}  {'Hz':>9}  {'label':<44} top kinetic-energy shares by body")
    for row in _mode_rows(model, report, top):
        shares = ", ".join(f"{b} {s:.2f}" for b, s in row["top_body_shares"].items())
        mark = " <- MLRF" if row["mode"] == report.mlrf_mode + 1 else ""
        typer.echo(
            f"{row['mode']:>4}  {row['frequency_hz']:9.4f}  {row['label']:<44} {shares}{mark}"
        )
    named = (
        f"{report.rule_name} = {report.rule}" if report.rule_name != report.rule else report.rule
    )
    typer.echo(
        f"MLRF = {report.mlrf_hz:.4f} Hz (mode {report.mlrf_mode + 1}, {report.mlrf_label}); "
        f"rule {named}"
    )
    notes = []
    if model.frame_bodies:
        notes.append(f"{'+'.join(model.frame_bodies)} energy share {report.frame_share:.3f}")
    if np.isfinite(report.mac):
        notes.append(f"MAC {report.mac:.3f} (margin {report.mac_margin:.3f})")
    if np.isfinite(report.dominance):
        runner = int(np.argmin(np.abs(report.frequencies_hz - report.runner_up_hz))) + 1
        notes.append(
            f"{report.dominance:.3f} of the compliance (runner-up mode {runner}, "
            f"{report.runner_up_hz:.4f} Hz, {report.runner_up_share:.3f}); "
            f"{report.participation:.3f} of its kinetic energy in the rule's DOF"
        )
    if report.cluster_size > 1:
        notes.append(
            f"repeated eigenvalue: {report.cluster_size} modes within the cluster tolerance"
        )
    if report.status != "ok":
        notes.append(f"status {report.status}")
    if notes:
        typer.echo("  " + "; ".join(notes))


def modes(
    formulation: FormulationOrBoth = None,
    rule: Annotated[str | None, typer.Option("--rule", "-r", help=RULE_HELP)] = None,
    params: ParamsFile = None,
    set_: Assignments = (),
    model: ModelName = DEFAULT_MODEL,
    top: Annotated[int, typer.Option("--top", help="How many body shares to show per mode.")] = 3,
    json_: JsonFlag = False,
) -> None:
    """Natural frequencies, mode labels, energy shares and the MLRF of one design.

    The model's reference values unless --params/--set say otherwise.

    Example: jaxvib modes --model halfcar --set k_f=5e4 --rule lowest
    """
    from jaxvib.evaluate import analyse

    mdl = get_model(model)
    if not 1 <= top <= len(mdl.bodies):
        raise UsageError(f"--top must be in 1..{len(mdl.bodies)} (the model's bodies); got {top}")
    values = load_parameters(model, params, set_).values
    # one formulation unless asked: each one is a compile of its own
    formulation = formulation or mdl.formulation
    names = mdl.formulations if formulation == "both" else (formulation,)
    for name in names:
        mdl.check_formulation(name)
    rule = rule or mdl.default_preset
    reports = [analyse(mdl, values, formulation=n, rule=rule) for n in names]
    if json_:
        first = _as_json(mdl, reports[0], top)
        if len(reports) > 1:
            first["by_formulation"] = {r.formulation: _as_json(mdl, r, top) for r in reports}
        echo_json(first)
        return
    for i, report in enumerate(reports):
        if i:
            typer.echo("")
        _print_table(mdl, report, top)


def params(
    params: Annotated[
        Path | None,
        typer.Option("--params", "-p", help="List this parameter file instead.", dir_okay=False),
    ] = None,
    set_: Assignments = (),
    model: ModelName = DEFAULT_MODEL,
    json_: JsonFlag = False,
) -> None:
    """Every model parameter with its value, unit, kind and source.

    The source is the paper's appendix row, or the assumption (docs/model.md; `jaxvib docs`
    prints where it is installed) that supplies the value."""
    pset = load_parameters(model, params, set_)
    if json_:
        echo_json(
            {
                name: {
                    "value": pset.values[name],
                    "unit": spec.unit,
                    "kind": spec.kind,
                    "source": spec.source,
                    "overridden": name in pset.overrides,
                }
                for name, spec in pset.specs.items()
            }
        )
        return
    typer.echo(f"parameters from {pset.origin}")
    typer.echo(f"{'name':<10} {'value':>12}  {'unit':<7} {'kind':<9} source")
    for name, spec in pset.specs.items():
        mark = " (overridden)" if name in pset.overrides else ""
        typer.echo(
            f"{name:<10} {pset.values[name]:>12.6g}  {spec.unit:<7} {spec.kind:<9} "
            f"{spec.source}{mark}"
        )


def docs() -> None:
    """Print the folder of the installed documentation (model.md and the other pages)."""
    folder = docs_folder()
    typer.echo(str(folder))
    for page in sorted(folder.glob("*.md")):
        typer.echo(f"  {page.name}")


def docs_folder() -> Path:
    """The documentation folder: ``jaxvib/docs`` of an installed wheel, or the ``docs/`` of the
    source checkout the package runs from (``PYTHONPATH=src``), where no wheel mapped it."""
    try:
        from importlib.resources import files

        folder = Path(str(files("jaxvib.docs")))
    except ModuleNotFoundError:
        folder = Path(__file__).resolve().parents[3] / "docs"
    if not (folder / "model.md").is_file():
        raise UsageError(f"no documentation found at {folder} (model.md is missing)")
    return folder


def register(app: typer.Typer) -> None:
    for command in (modes, params, docs):
        app.command()(cli_errors(command))
