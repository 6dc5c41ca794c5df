"""``jaxvib sweep`` (one-at-a-time sweep of one input) and ``jaxvib table3`` (the paper's
Table III and Fig. 4 re-run for every formulation and MLRF rule, with a report)."""

from pathlib import Path
from typing import Annotated

import typer

from jaxvib.cli.common import (
    FORMULATION_HELP,
    Assignments,
    FormulationOrBoth,
    JsonFlag,
    ModelName,
    NoProgress,
    OutDir,
    ParamsFile,
    RuleOrPreset,
    UsageError,
    check_output_path,
    cli_errors,
    echo_json,
    echo_lines,
    echo_warnings,
    load_parameters,
    make_parents,
    model_analysis_out,
)
from jaxvib.cli.progress import Progress, compute_and_write
from jaxvib.models import DEFAULT_MODEL, get_model
from jaxvib.report.sweep import sweep_lines

DEFAULT_K = 6  # frequencies a sweep reports unless told (fewer on a model with fewer modes)


def _formulations(model, option: str | None) -> tuple[str, ...]:
    """``--formulation``: one of the model's, ``both`` (all of them) or None (the default)."""
    if option is None:
        return (model.formulation,)
    if option == "both":
        return tuple(model.formulations)
    return (model.check_formulation(option),)


def _write_table(rows: list[dict], out: Path) -> None:
    """Sweep rows as CSV or Parquet (atomic: jaxvib.store.atomic)."""
    import pyarrow as pa

    from jaxvib.store.atomic import write_table, write_text

    make_parents(out)
    if out.suffix == ".parquet":
        write_table(out, pa.Table.from_pylist(rows))
    else:
        import pandas as pd

        write_text(out, pd.DataFrame(rows).to_csv(index=False))


def sweep(
    param: Annotated[
        str,
        typer.Option(
            "--param",
            help="A model parameter (see jaxvib params) or one of the model's named inputs.",
        ),
    ],
    values: Annotated[
        str | None, typer.Option("--values", help="Comma list of values (SI units).")
    ] = None,
    range_: Annotated[
        str | None, typer.Option("--range", help="LOW:HIGH:N, N points (SI units).")
    ] = None,
    log: Annotated[bool, typer.Option("--log", help="Geometric spacing for --range.")] = False,
    formulation: FormulationOrBoth = None,
    rule: RuleOrPreset = None,
    params: ParamsFile = None,
    set_: Assignments = (),
    k: Annotated[
        int | None,
        typer.Option(
            "--k",
            help="How many lowest frequencies to report (default: 6, or all "
            "of the model's modes if it has fewer).",
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Store rows in FILE (.csv/.parquet).")
    ] = None,
    figure: Annotated[
        Path | None,
        typer.Option("--figure", help="Write the sweep curve (MLRF against the input) as a PNG."),
    ] = None,
    model: ModelName = DEFAULT_MODEL,
    json_: JsonFlag = False,
    no_progress: NoProgress = False,
) -> None:
    """MLRF and the lowest frequencies along a one-at-a-time sweep.

    A named input of the model sets several parameters (tied springs, a block moved with
    its mounts). Every value is checked like --set checks it. -f both runs each
    formulation.

    Example: jaxvib sweep --param NAME --range LOW:HIGH:8 -f both
    """
    from jaxvib.analysis.sweep import resolve_rule, run_sweep, sweep_values

    mdl = get_model(model)
    formulations = _formulations(mdl, formulation)
    k = min(DEFAULT_K, mdl.n_dof) if k is None else k
    if not 1 <= k <= mdl.n_dof:
        raise UsageError(f"--k must be in 1..{mdl.n_dof}; got {k}")
    if (values is None) == (range_ is None):
        raise UsageError("give exactly one of --values V1,V2,... or --range LOW:HIGH:N")
    if out is not None:
        check_output_path(out, "--out", suffixes=(".csv", ".parquet"))
    if figure is not None:
        check_output_path(figure, "--figure", suffixes=(".png",))
    points = sweep_values(values, range_, log=log, n_dof=mdl.n_dof)
    base = load_parameters(model, params, set_)
    mlrf_rule = resolve_rule(mdl, rule if rule is not None else mdl.default_preset)
    with Progress("sweep", unit="designs", live=not no_progress) as bar:
        results = []
        for f in formulations:
            bar.step(f"compiling and sweeping ({f})", len(results) * points.size,
                     len(formulations) * points.size)  # fmt: skip
            results.append(
                run_sweep(mdl, base, param, points, formulation=f, rule=mlrf_rule, n_frequencies=k)
            )
        bar.step("swept", len(results) * points.size)
        rows = [row for result in results for row in result.rows()]
        bar.phase("writing")
        if out is not None:
            _write_table(rows, out)
        if figure is not None:
            from jaxvib.report.sweep import sweep_png

            sweep_png(results, figure, log_x=log)
    echo_warnings(f"{r.formulation}: {r.low_frame_warning}" for r in results if r.low_frame_warning)
    if json_:
        echo_json(
            {
                "input": param,
                "targets": dict(results[0].targets),
                "formulations": list(formulations),
                "rule": results[0].rule,
                "rule_name": mlrf_rule.name,
                "rows": rows,
            }
        )
        return
    echo_lines(sweep_lines(results, k))
    for path in (out, figure):  # one line a file, as table3's
        if path is not None:
            typer.echo(f"wrote {path}")


def table3(
    out: OutDir = None,
    data: Annotated[
        Path | None,
        typer.Option(
            "--data",
            help="A Table III description (TOML, with the CSV of the same name beside it); "
            "default: the copy shipped with the model.",
        ),
    ] = None,
    formulation: Annotated[
        str, typer.Option("--formulation", "-f", help=FORMULATION_HELP)
    ] = "both",
    rule: Annotated[
        list[str],
        typer.Option(
            "--rule",
            "-r",
            help="Rules to run through the evaluator besides the default preset (repeatable; "
            "default: every preset and its MAC-tracked form).",
        ),
    ] = (),
    no_figure: Annotated[bool, typer.Option("--no-figure", help="Skip the PNG.")] = False,
    model: ModelName = DEFAULT_MODEL,
    json_: JsonFlag = False,
    no_progress: NoProgress = False,
) -> None:
    """Re-run the model's Table III sweeps and write a report.

    For each formulation and MLRF rule: results.csv, per-sweep tables, metrics.csv,
    fig4.png and REPORT.md under --out (default: DIR_analyses/table3 beside the run DIR of
    the model's built-in study, where jaxvib report of that run finds it). --json prints the
    per-sweep summary, the metrics and the files.
    """
    from jaxvib.analysis.table3 import load_table3
    from jaxvib.analysis.table3_search import run_table3_search
    from jaxvib.report.table3 import write_table3_report

    mdl = get_model(model)
    names = _formulations(mdl, formulation)
    out = model_analysis_out(out, mdl, "table3")
    sweeps = load_table3(data if data is not None else mdl.reference_data_path("table3"))
    base = mdl.reference_parameters().values
    typer.echo(
        f"Table III: {len(sweeps)} sweeps x {len(names)} formulation(s): every fixed mode, "
        "share rule, preset and tracked preset",
        err=json_,  # stdout holds the JSON object alone
    )
    run, paths = compute_and_write(
        "table3", "rules", live=not no_progress, writing="writing the report",
        compute=lambda bar: run_table3_search(mdl, base, sweeps, formulations=names,
                                              rules=tuple(rule), progress=bar),
        write=lambda run: write_table3_report(out, run, mdl, sweeps, figure=not no_figure),
    )  # fmt: skip
    if json_:
        echo_json(
            {
                "model": mdl.name,
                "formulations": list(names),
                "sweeps": list(sweeps),
                "rules": list(run.rules),
                "default_rule": run.default_rule,
                "default_formulation": run.default_formulation,
                "summary": run.summary.to_dict("records"),
                "metrics": run.metrics.to_dict("records"),
                "files": [str(path) for path in paths],
            }
        )
        return
    for row in run.summary.itertuples(index=False):
        typer.echo(
            f"  {row.sweep:<11} best {row.best_rule} ({row.best_reading}, "
            f"{row.best_formulation}) {row.best_mean_rel_err:.3f}; best fixed mode "
            f"{row.best_mode} {row.best_mode_mean_rel_err:.3f}; floor "
            f"{row.nearest_floor:.3f}; default {row.default_mean_rel_err:.3f}"
        )
    for path in paths:
        typer.echo(f"wrote {path}")


def register(app: typer.Typer) -> None:
    for command in (sweep, table3):
        app.command()(cli_errors(command))
