"""``jaxvib sensitivity`` (Sobol + DGSM + linear shares of a study's MLRF), ``jaxvib shapley``
(Shapley effects, for dependent inputs) and ``jaxvib morris`` (screening)."""

from pathlib import Path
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
    check_positive,
    cli_errors,
    echo_result,
    echo_study,
)
from jaxvib.cli.progress import compute_and_write

DEFAULT_N = 4096  # base rows: 4096 (d + 2) = 32768 MLRF evaluations for the default study

DropMixed = Annotated[
    bool,
    typer.Option(
        "--drop-mixed",
        help="Treat designs with status mixed as failed (default: they are used).",
    ),
]


def sensitivity(
    study_file: StudyFile = None,
    n: Annotated[
        int,
        typer.Option(
            "--n",
            "-n",
            help="Base rows N of the Saltelli design (N (d + 2) MLRF evaluations); a power "
            "of 2 keeps the Sobol sequence balanced.",
        ),
    ] = DEFAULT_N,
    target_halfwidth: Annotated[
        float | None,
        typer.Option(
            "--target-halfwidth",
            help="Double N until every S1/ST CI half-width is below this (up to --max-n).",
        ),
    ] = None,
    max_n: Annotated[
        int | None, typer.Option("--max-n", help="Largest N when growing (default 16 x --n).")
    ] = None,
    bootstrap: Annotated[int, typer.Option("--bootstrap", help="Bootstrap resamples.")] = 1000,
    confidence: Confidence = 0.95,
    second_order: Annotated[
        bool,
        typer.Option(
            "--second-order",
            help="Add the second-order indices S2 with CIs (Saltelli 2002: N (2d + 2) "
            "evaluations).",
        ),
    ] = False,
    drop_mixed: DropMixed = False,
    out: OutDir = None,
    json_: JsonFlag = False,
    no_progress: NoProgress = False,
) -> None:
    """Sobol, DGSM and linear-share sensitivities of a study's MLRF.

    First-order (Saltelli 2010) and total (Jansen) Sobol indices with bootstrap CIs, DGSM
    upper bounds on the total indices and linearised variance shares for every varied
    parameter, from one Saltelli A, B, AB_i design (and BA_i with --second-order). The
    memory a design needs is estimated first and a design that does not fit is refused.
    With --target-halfwidth the convergence table (N, index, CI half-width per doubling)
    is printed and written with its figure (convergence.parquet, convergence.png).

    Example: jaxvib sensitivity --n 4096 --target-halfwidth 0.02 --max-n 32768
    """
    from jaxvib.analysis.study_sensitivity import study_sensitivity
    from jaxvib.report.sensitivity import study_json, study_lines, write_study_outputs
    from jaxvib.study import load_study

    study = load_study(study_file)
    check_minimums(("--n", n, 2))
    check_positive(target_halfwidth, "--target-halfwidth")
    check_minimums(("--bootstrap", bootstrap, 10))
    if max_n is None:
        max_n = 16 * n if target_halfwidth is not None else n
    if max_n < n:
        raise UsageError(f"--max-n ({max_n}) must be >= --n ({n})")
    out_dir = analysis_out(out, study, "sensitivity")
    per_row = (2 if second_order else 1) * len(study.varied) + 2
    echo_study(study, "Sobol/DGSM of the MLRF", f"N = {n} (x {per_row} evaluations)")

    def compute(bar):
        def step(r) -> None:  # each doubling of N, above the live line
            bar.note(f"  N = {r.n}: max CI half-width {r.max_halfwidth:.4f}")

        return study_sensitivity(
            study, n=n, target_halfwidth=target_halfwidth, max_n=max_n, n_boot=bootstrap,
            confidence=confidence, on_step=step, second_order=second_order,
            keep_mixed=not drop_mixed, progress=bar,
        )  # fmt: skip

    res, files = compute_and_write(
        "sensitivity", "evaluations", live=not no_progress, compute=compute,
        write=lambda res: write_study_outputs(res, out_dir, study, second_order=second_order,
                                              target_halfwidth=target_halfwidth),
    )  # fmt: skip
    path = Path(files.pop("table"))
    if res.low_frame_warning:
        typer.echo(res.low_frame_warning, err=True)
    echo_result(
        json_, lambda: {**study_json(res, path), "files": files}, lambda: study_lines(res, path),
        files.values(),
    )  # fmt: skip


def shapley(
    study_file: StudyFile = None,
    permutations: Annotated[
        int,
        typer.Option(
            "--permutations",
            "-m",
            help="Random permutations M (each (d - 1) N_o N_i evaluations).",
        ),
    ] = 2000,
    n_var: Annotated[
        int, typer.Option("--n-var", help="Independent draws N_v for the output variance.")
    ] = 4000,
    outer: Annotated[
        int, typer.Option("--outer", help="Outer draws N_o per conditional cost.")
    ] = 1,
    inner: Annotated[int, typer.Option("--inner", help="Inner draws N_i per outer draw.")] = 3,
    confidence: Confidence = 0.95,
    target_halfwidth: Annotated[
        float | None,
        typer.Option(
            "--target-halfwidth",
            help="Double the permutations until every CI half-width is below this.",
        ),
    ] = None,
    max_permutations: Annotated[
        int, typer.Option("--max-permutations", help="Most permutations --target-halfwidth uses.")
    ] = 64000,
    drop_mixed: DropMixed = False,
    out: OutDir = None,
    json_: JsonFlag = False,
    no_progress: NoProgress = False,
) -> None:
    """Shapley effects of a study's MLRF, for correlated (or independent) inputs.

    Song, Nelson and Staum (2016) random-permutation estimator with exact conditional
    sampling from the study's Gaussian copula; the effects share Var(MLRF) among the
    inputs and sum to 1. CIs by the delta method over the permutations.

    Example: jaxvib shapley study.toml --permutations 2000 --n-var 4000
    """
    from jaxvib.analysis.shapley import study_shapley
    from jaxvib.report.shapley import shapley_json, shapley_lines, write_shapley_outputs
    from jaxvib.study import load_study

    study = load_study(study_file)
    check_minimums(("--permutations", permutations, 2), ("--n-var", n_var, 2),
                   ("--outer", outer, 1), ("--inner", inner, 2))  # fmt: skip
    check_confidence(confidence)
    check_positive(target_halfwidth, "--target-halfwidth")
    if max_permutations < permutations:
        raise UsageError(
            f"--max-permutations must be >= --permutations; got {max_permutations} < {permutations}"
        )
    out_dir = analysis_out(out, study, "shapley")
    n_evaluations = n_var + permutations * (len(study.varied) - 1) * outer * inner
    echo_study(study, "Shapley effects of the MLRF", f"{n_evaluations} evaluations")
    res, files = compute_and_write(
        "shapley", "evaluations", live=not no_progress,
        compute=lambda bar: study_shapley(
            study, n_permutations=permutations, n_var=n_var, n_outer=outer, n_inner=inner,
            confidence=confidence, keep_mixed=not drop_mixed, target_halfwidth=target_halfwidth,
            max_permutations=max_permutations, progress=bar,
        ),
        write=lambda res: write_shapley_outputs(res, out_dir, study),
    )  # fmt: skip
    wrote = (files["table"], files["png"])
    echo_result(json_, lambda: shapley_json(res, files), lambda: shapley_lines(res), wrote)


def morris(
    study_file: StudyFile = None,
    trajectories: Annotated[
        int,
        typer.Option("--trajectories", "-r", help="Trajectories r (r (d + 1) evaluations)."),
    ] = 200,
    levels: Annotated[int, typer.Option("--levels", help="Grid levels p (even).")] = 4,
    mapping: Annotated[
        str,
        typer.Option(
            "--mapping",
            help="grid (levels at the bounds: the standard design, as SALib's; bounded inputs) "
            "or centred-quantile (the centres of p equal-probability intervals: finite for "
            "unbounded inputs, smaller steps).",
        ),
    ] = "grid",
    bootstrap: Annotated[
        int, typer.Option("--bootstrap", help="Bootstrap resamples of mu*.")
    ] = 1000,
    confidence: Confidence = 0.95,
    drop_mixed: DropMixed = False,
    out: OutDir = None,
    json_: JsonFlag = False,
    no_progress: NoProgress = False,
) -> None:
    """Morris screening of a study's MLRF, compared with its exact-gradient DGSM.

    Elementary effects along r one-at-a-time trajectories of a p-level grid (mu, mu*,
    sigma, a bootstrap interval of mu*), and at the same points the exact gradients'
    E|df/du| and DGSM, with their rank agreement.

    Example: jaxvib morris --trajectories 200 --levels 4
    """
    from jaxvib.analysis.morris import study_morris
    from jaxvib.report.morris import morris_json, morris_lines, write_morris_outputs
    from jaxvib.study import load_study

    study = load_study(study_file)
    check_minimums(("--trajectories", trajectories, 2))
    if levels < 2 or levels % 2:
        raise UsageError(f"--levels must be an even number >= 2; got {levels}")
    from jaxvib.estimators.morris import MAPPINGS  # lazy: numpy stays out of --help

    if mapping not in MAPPINGS:
        raise UsageError(f"--mapping must be one of {', '.join(MAPPINGS)}; got {mapping!r}")
    check_minimums(("--bootstrap", bootstrap, 10))
    check_confidence(confidence)
    out_dir = analysis_out(out, study, "morris")
    n_evaluations = trajectories * (len(study.varied) + 1)
    echo_study(study, "Morris screening of the MLRF", f"{n_evaluations} evaluations")
    res, files = compute_and_write(
        "morris", "trajectories", live=not no_progress,
        compute=lambda bar: study_morris(
            study, r=trajectories, levels=levels, n_boot=bootstrap, confidence=confidence,
            keep_mixed=not drop_mixed, mapping=mapping, progress=bar,
        ),
        write=lambda res: write_morris_outputs(res, out_dir, study),
    )  # fmt: skip
    wrote = (files["table"], files["png"])
    echo_result(json_, lambda: morris_json(res, files), lambda: morris_lines(res), wrote)


def register(app: typer.Typer) -> None:
    for command in (sensitivity, shapley, morris):
        app.command()(cli_errors(command))
