"""``jaxvib reliability``: P(MLRF < F) or P(MLRF > F) by Monte Carlo, FORM, importance
sampling, subset simulation, NAIS, multi-start FORM and SORM side by side, with the solver
calls each used and the failure regions found."""

from typing import Annotated

import typer

from jaxvib.cli.common import (
    JsonFlag,
    NoProgress,
    OutDir,
    StudyFile,
    TableFormat,
    UsageError,
    analysis_out,
    check_positive_finite,
    check_table_format,
    cli_errors,
    echo_json,
    echo_lines,
    echo_warnings,
    writing_to,
)
from jaxvib.cli.progress import compute_and_write

BETA_CERTAIN = 4.753  # FORM beta below -BETA_CERTAIN: P(event) > 1 - 1e-6


def _targets(text: str) -> list[float]:
    try:
        values = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise UsageError(
            f"--targets: expected comma-separated probabilities; got {text!r}"
        ) from None
    bad = [v for v in values if not 0.0 < v < 1.0]
    if bad or not values:
        raise UsageError(f"--targets: probabilities must be in (0, 1); got {text!r}")
    return values


def reliability(
    study_file: StudyFile = None,
    below: Annotated[
        list[float], typer.Option("--below", help="Threshold F (Hz): P(MLRF < F); repeatable.")
    ] = (),
    above: Annotated[
        list[float], typer.Option("--above", help="Threshold F (Hz): P(MLRF > F); repeatable.")
    ] = (),
    targets: Annotated[
        str,
        typer.Option(
            "--targets",
            help="Without --below/--above: choose one threshold (below) per target P, from the "
            "quantile of an independent selection sample where it has >= 50 hits, else by "
            "inverse FORM.",
        ),
    ] = "1e-1,1e-2,1e-4",
    n_mc: Annotated[int, typer.Option("--mc", help="Monte-Carlo samples (0: skip MC).")] = 20000,
    n_select: Annotated[
        int | None, typer.Option("--select", help="Selection sample for --targets (default: --mc).")
    ] = None,
    n_is: Annotated[
        int, typer.Option("--is", help="Importance samples at FORM's design point (0: skip IS).")
    ] = 2000,
    n_subset: Annotated[
        int,
        typer.Option("--subset", help="Subset simulation: points per level, p0 = 0.1 (0: skip)."),
    ] = 1000,
    n_nais: Annotated[
        int, typer.Option("--nais", help="NAIS: points per adaptation level (0: skip).")
    ] = 1000,
    n_nais_final: Annotated[
        int, typer.Option("--nais-final", help="NAIS: points of its estimating sample.")
    ] = 2000,
    with_sorm: Annotated[
        bool, typer.Option("--sorm/--no-sorm", help="SORM at each design point (exact Hessian).")
    ] = True,
    seed: Annotated[
        int | None, typer.Option("--seed", help="MC/IS seed (default: the study's).")
    ] = None,
    out: OutDir = None,
    fmt: TableFormat = "parquet",
    as_json: JsonFlag = False,
    no_progress: NoProgress = False,
) -> None:
    """Reliability of the MLRF by every method, side by side.

    Monte Carlo (Wilson CI), FORM (iHL-RF design point, beta, importance factors) and
    importance sampling at its design point (both see one failure region only), subset
    simulation (Au-Beck CI) and NAIS (the recommended estimate; both find every region
    their levels reach and list them), FORM from a start in each region (every design
    point, Ditlevsen's series bounds) and SORM (Breitung, Tvedt) from the exact Hessian."""
    from jaxvib.analysis.reliability import reliability as run
    from jaxvib.report.reliability import reliability_lines
    from jaxvib.report.reliability.files import write_reliability_outputs
    from jaxvib.report.reliability.to_json import reliability_json
    from jaxvib.study import load_study

    if below and above:
        raise UsageError("give --below or --above, not both (one direction per run)")
    check_table_format(fmt)
    _check_counts(n_mc=n_mc, n_select=n_select, n_is=n_is, n_subset=n_subset, n_nais=n_nais,
                  n_nais_final=n_nais_final)  # fmt: skip
    direction = "above" if above else "below"
    thresholds = list(above or below)
    for f in thresholds:
        check_positive_finite(f, f"--{direction}", "Hz")
    chosen = [] if thresholds else _targets(targets)
    study = load_study(study_file)
    out = analysis_out(out, study, "reliability")

    def write(res):
        with writing_to(out):
            return write_reliability_outputs(res, out, study, fmt=fmt)

    res, files = compute_and_write(
        "reliability", "steps", live=not no_progress,
        compute=lambda bar: run(
            study, thresholds=thresholds, direction=direction, targets=chosen, n_mc=n_mc,
            n_select=n_select, n_is=n_is, n_subset=n_subset, n_nais=n_nais,
            n_nais_final=n_nais_final, with_sorm=with_sorm, seed=seed, progress=bar,
        ),
        write=write,
    )  # fmt: skip
    echo_warnings(trivial_thresholds(res))
    if as_json:
        echo_json(reliability_json(res, files))
    else:
        echo_lines(reliability_lines(res), wrote=files.values())


def _check_counts(*, n_mc, n_select, n_is, n_subset, n_nais, n_nais_final) -> None:
    """Every sample count >= 0, subset simulation's a multiple of 10 (p0 = 0.1), NAIS's final
    sample >= 2 where NAIS runs."""
    counts = {"--mc": n_mc, "--is": n_is, "--subset": n_subset, "--nais": n_nais}
    counts["--nais-final"] = n_nais_final
    if n_select is not None:
        counts["--select"] = n_select
    bad = [f"{k} {v}" for k, v in counts.items() if v < 0]
    if bad:
        raise UsageError(f"sample counts must be >= 0; got {', '.join(bad)}")
    if n_subset and (n_subset < 20 or n_subset % 10):
        raise UsageError(f"--subset must be a multiple of 10, >= 20; got {n_subset}")
    if n_nais and n_nais_final < 2:
        raise UsageError(f"--nais-final must be >= 2; got {n_nais_final}")


def trivial_thresholds(res) -> list[str]:
    """A warning for each threshold whose event holds for every Monte-Carlo sample, or (without
    MC) whose FORM index says P > 1 - 1e-6: F beyond the whole MLRF distribution is almost
    always a slip (a unit, a digit), and its P = 1 with beta << 0 answers no question."""
    import numpy as np  # lazy: see jaxvib.cli

    values = np.asarray(res.mc_values, dtype=np.float64)
    values = values[np.isfinite(values)]
    lines = []
    for row in res.rows:
        f, sense = row.threshold, row.direction
        if values.size:
            inside = np.all(values < f) if sense == "below" else np.all(values > f)
            if inside:
                side = "above" if sense == "below" else "below"
                edge = values.max() if sense == "below" else values.min()
                lines.append(
                    f"--{sense} {f:g} Hz is {side} every one of the {values.size} Monte-Carlo "
                    f"MLRF values ({'max' if sense == 'below' else 'min'} {edge:.4g} Hz): "
                    f"P(MLRF {'<' if sense == 'below' else '>'} F) is 1 to sampling precision "
                    "and FORM's beta is meaningless; choose F inside the MLRF's range"
                )
        elif np.isfinite(row.form.beta) and row.form.beta < -BETA_CERTAIN:
            lines.append(
                f"--{sense} {f:g} Hz: FORM beta = {row.form.beta:.3g}, P(MLRF "
                f"{'<' if sense == 'below' else '>'} F) > 1 - 1e-6: F lies beyond the MLRF's "
                "range; choose F inside it"
            )
    return lines


def register(app: typer.Typer) -> None:
    app.command()(cli_errors(reliability))
