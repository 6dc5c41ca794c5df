"""``jaxvib optimise``: robust design of chosen variables against a study's other inputs."""

from typing import Annotated

import typer

from jaxvib.cli.common import (
    Confidence,
    JsonFlag,
    NoProgress,
    OutDir,
    StudyFile,
    UsageError,
    analysis_out,
    check_confidence,
    check_minimums,
    check_positive_finite,
    cli_errors,
    echo_result,
)
from jaxvib.cli.progress import compute_and_write


def parse_bounds(items: list[str], *, option: str = "--bounds") -> dict[str, tuple[float, float]]:
    """``NAME=LOW:HIGH`` items -> {name: (low, high)}; one clear error per bad item."""
    out = {}
    for item in items:
        name, sep, rest = item.partition("=")
        low, sep2, high = rest.partition(":")
        try:
            if not (sep and sep2 and name.strip()):
                raise ValueError
            lo, hi = float(low), float(high)
        except ValueError:
            raise UsageError(f"{option} {item!r}: expected NAME=LOW:HIGH, e.g. x=0.5:4") from None
        if not lo < hi:
            raise UsageError(f"{option} {item!r}: LOW must be < HIGH; got {lo}, {hi}")
        out[name.strip()] = (lo, hi)
    return out


def parse_values(items: list[str], *, option: str) -> dict[str, float]:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not (sep and name.strip()):
                raise ValueError
            out[name.strip()] = float(value)
        except ValueError:
            raise UsageError(f"{option} {item!r}: expected NAME=VALUE (SI units)") from None
    return out


def optimise(
    study_file: StudyFile = None,
    design: Annotated[
        list[str],
        typer.Option(
            "--design",
            "-d",
            help="Design variable (a study input or model parameter); "
            "repeatable. The study's other varied inputs are the tolerances.",
        ),
    ] = (),
    statistic: Annotated[
        str, typer.Option("--statistic", help="mean | quantile | mean-ksd | prob-below")
    ] = "quantile",
    q: Annotated[
        float, typer.Option("--q", help="Quantile level for --statistic quantile.")
    ] = 0.05,
    k: Annotated[float, typer.Option("--k", help="k of mean - k sd.")] = 2.0,
    below: Annotated[float | None, typer.Option("--below", help="F (Hz) of P(MLRF < F).")] = None,
    bandwidth: Annotated[
        float | None,
        typer.Option(
            "--bandwidth",
            help="Logistic smoothing width h (Hz) for prob-below "
            "(default 0.25 sd(f) n^-1/5 at the start design).",
        ),
    ] = None,
    bounds: Annotated[
        list[str],
        typer.Option("--bounds", help="NAME=LOW:HIGH (SI); default: a varied input's range."),
    ] = (),
    start: Annotated[
        list[str], typer.Option("--start", help="NAME=VALUE start (default nominal).")
    ] = (),
    rule: Annotated[
        str | None, typer.Option("--rule", "-r", help="MLRF rule (default: the study's).")
    ] = None,
    n: Annotated[
        int, typer.Option("--n", "-n", help="SAA sample size (common random numbers).")
    ] = 1024,
    n_verify: Annotated[
        int, typer.Option("--n-verify", help="Fresh MC rows for the check.")
    ] = 4096,
    verify_seed: Annotated[
        int | None, typer.Option("--verify-seed", help="Default: study seed + 1.")
    ] = None,
    max_iter: Annotated[int, typer.Option("--max-iter", help="L-BFGS-B iterations at most.")] = 50,
    confidence: Confidence = 0.95,
    out: OutDir = None,
    json_: JsonFlag = False,
    no_progress: NoProgress = False,
) -> None:
    """Robust design: optimise a statistic of the MLRF over bounded design variables.

    Maximise a statistic of the MLRF (mean, quantile, mean - k sd) or minimise
    P(MLRF < F) over bounded design variables, with exact pathwise gradients of the
    Monte-Carlo statistic (common random numbers) and L-BFGS-B; the improvement is
    verified on an independent fresh sample.

    Example: jaxvib optimise STUDY -d NAME -d NAME --statistic quantile (design variables
    are varied inputs of the study; the other varied inputs act as tolerances)
    """
    from jaxvib.analysis.robust import STATISTICS, Statistic, optimise, problem_from_study
    from jaxvib.report.robust import as_json, table_text, write_outputs
    from jaxvib.study import load_study

    if not design:
        raise UsageError("give at least one --design NAME")
    if statistic not in STATISTICS:
        raise UsageError(f"--statistic {statistic!r}: use one of {', '.join(STATISTICS)}")
    if statistic == "prob-below" and below is None:
        raise UsageError("--statistic prob-below needs --below F (Hz)")
    check_positive_finite(below, "--below", "Hz")
    check_positive_finite(bandwidth, "--bandwidth", "Hz")
    check_minimums(("--n", n, 8), ("--n-verify", n_verify, 0))
    check_confidence(confidence)
    study = load_study(study_file)
    out_dir = analysis_out(out, study, "optimise")
    problem = problem_from_study(
        study, design, bounds=parse_bounds(bounds),
        start=parse_values(start, option="--start"), rule=rule,
    )  # fmt: skip
    stat = Statistic(
        statistic, q=q, k=k, below=float("nan") if below is None else below,
        bandwidth=float("nan") if bandwidth is None else bandwidth,
    )  # fmt: skip
    typer.echo(
        f"study {study.source}: {stat.describe()} over {', '.join(design)}; "
        f"tolerances {', '.join(t.name for t in problem.tolerances)}",
        err=True,
    )
    res, files = compute_and_write(
        "optimise", "iterations", live=not no_progress,
        compute=lambda bar: optimise(
            problem, stat, n=n, n_verify=n_verify, verify_seed=verify_seed,
            max_iter=max_iter, confidence=confidence, progress=bar,
        ),
        write=lambda res: write_outputs(res, out_dir, study),
    )  # fmt: skip
    echo_result(json_, lambda: as_json(res, files), lambda: [table_text(res)], files.values())


def register(app: typer.Typer) -> None:
    app.command()(cli_errors(optimise))
