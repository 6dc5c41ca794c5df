"""``jaxvib gradient``: dMLRF/dp and elasticities of every parameter at one design."""

from pathlib import Path
from typing import Annotated

import typer

from jaxvib.cli.common import (
    Assignments,
    JsonFlag,
    ModelName,
    ParamsFile,
    RuleOrPreset,
    UsageError,
    check_output_path,
    cli_errors,
    echo_json,
    echo_lines,
    load_parameters,
)
from jaxvib.models import DEFAULT_MODEL, get_model


def gradient(
    formulation: Annotated[
        str | None,
        typer.Option(
            "--formulation", "-f", help="One of the model's formulations (default: its own)."
        ),
    ] = None,
    rule: RuleOrPreset = None,
    params: ParamsFile = None,
    set_: Assignments = (),
    model: ModelName = DEFAULT_MODEL,
    top: Annotated[
        int, typer.Option("--top", help="Show the N largest |elasticities| (0: all parameters).")
    ] = 15,
    fd: Annotated[
        bool,
        typer.Option("--fd", help="Add a central finite-difference check of every derivative."),
    ] = False,
    tornado: Annotated[
        Path | None,
        typer.Option(
            "--tornado",
            help="Write a tornado chart of the top elasticities (PNG).",
            dir_okay=False,
        ),
    ] = None,
    json_: JsonFlag = False,
) -> None:
    """Gradient and elasticities of the MLRF at one design.

    dMLRF/dp (autodiff, exact eigenvalue derivative) and elasticities d ln f / d ln p of
    every parameter, ranked by |elasticity|.

    Example: jaxvib gradient --set NAME=VALUE --top 10 --fd --tornado tornado.png
    """
    from jaxvib.analysis.local import local_sensitivity
    from jaxvib.analysis.sweep import resolve_rule
    from jaxvib.evaluate import CLUSTER_RTOL
    from jaxvib.report.sensitivity import local_lines
    from jaxvib.report.tornado import tornado_chart

    mdl = get_model(model)
    formulation = mdl.check_formulation(formulation or mdl.formulation)
    mlrf_rule = resolve_rule(mdl, rule or mdl.default_preset)
    if top < 0:
        raise UsageError(f"--top must be >= 0; got {top}")
    if tornado is not None:
        check_output_path(tornado, "--tornado", suffixes=(".png",))
    pset = load_parameters(model, params, set_)
    res = local_sensitivity(mdl, pset, formulation=formulation, rule=mlrf_rule, fd=fd)
    if tornado is not None:
        tornado_chart(res, tornado, top=top or len(res.rows))
    if json_:
        obj = res.to_dict(top or None)
        obj["model"] = mdl.name
        obj["cluster_tolerance"] = CLUSTER_RTOL
        obj["tornado"] = str(tornado) if tornado is not None else None
        echo_json(obj)
        return
    echo_lines(local_lines(res, top or None), wrote=() if tornado is None else (tornado,))


def register(app: typer.Typer) -> None:
    app.command()(cli_errors(gradient))
