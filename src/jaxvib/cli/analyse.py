"""``jaxvib analyse RUN_DIR``: given-data indices (S1, Borgonovo's delta, HSIC) from a finished
run's rows, and active subspace, DGSM and linear shares from its stored gradients (no new
solves)."""

from pathlib import Path
from typing import Annotated

import typer

from jaxvib.cli.common import (
    JsonFlag,
    NoProgress,
    OutDir,
    UsageError,
    check_output_path,
    cli_errors,
    echo_json,
)
from jaxvib.cli.progress import Progress


def analyse(
    run_dir: Annotated[Path, typer.Argument(help="A results directory written by jaxvib run.")],
    n_boot: Annotated[
        int, typer.Option("--boot", help="Bootstrap replicates of the active subspace (0: none).")
    ] = 500,
    gd_boot: Annotated[
        int, typer.Option("--gd-boot", help="Bootstrap replicates of the given-data S1 and delta.")
    ] = 100,
    hsic_rows: Annotated[
        int, typer.Option("--hsic-rows", help="Rows (a seeded random subset) the n x n HSIC uses.")
    ] = 1000,
    hsic_permutations: Annotated[
        int,
        typer.Option("--hsic-permutations", help="Permutations for the HSIC p-value (0: none)."),
    ] = 100,
    hsic_subsets: Annotated[
        int,
        typer.Option(
            "--hsic-subsets",
            help="Row subsets (disjoint where the rows suffice) whose HSIC tests give the "
            "interval of R2-HSIC and the verdict.",
        ),
    ] = 5,
    given_data: Annotated[
        bool,
        typer.Option("--given-data/--no-given-data", help="Compute the given-data indices."),
    ] = True,
    confidence: Annotated[float, typer.Option("--confidence", help="Interval level.")] = 0.95,
    keep_clusters: Annotated[
        bool,
        typer.Option(
            "--keep-clusters",
            help="Keep rows whose selected mode is in a cluster (mlrf_cluster > 1).",
        ),
    ] = False,
    drop_mixed: Annotated[
        bool,
        typer.Option(
            "--drop-mixed",
            help="Leave rows with status mixed out of the active subspace and DGSM (the "
            "given-data indices are reported both ways).",
        ),
    ] = False,
    out: OutDir = None,
    fmt: Annotated[str, typer.Option("--format", help="Table format: parquet or csv.")] = "parquet",
    as_json: JsonFlag = False,
    no_progress: NoProgress = False,
) -> None:
    """Given-data indices, active subspace and DGSM of a finished run, with no new solves.

    Given-data first-order indices (rank partition), Borgonovo's delta and HSIC from the
    rows of any mc/lhs/sobol run, with the mixed rows kept and dropped; where the run
    stored gradients, the active subspace (eigenvalues, first direction, bootstrap
    intervals, sufficient-summary plot), DGSM and linear shares."""
    from jaxvib.analysis.active import has_gradients, run_study
    from jaxvib.store import read_results
    from jaxvib.store.layout import analysis_dir

    if fmt not in ("parquet", "csv"):
        raise UsageError(f"--format must be parquet or csv; got {fmt!r}")
    for flag, value, low in (
        ("--boot", n_boot, 0),
        ("--gd-boot", gd_boot, 2),
        ("--hsic-rows", hsic_rows, 4),
        ("--hsic-permutations", hsic_permutations, 0),
        ("--hsic-subsets", hsic_subsets, 1),
    ):
        if value < low:
            raise UsageError(f"{flag} must be >= {low}; got {value}")
    if not 0.0 < confidence < 1.0:
        raise UsageError(f"--confidence must be in (0, 1); got {confidence}")
    if not run_dir.is_dir():
        raise UsageError(f"{run_dir}: no such run directory")
    # outside the run directory: a run directory holds only what the store writes
    out_dir = out if out is not None else analysis_dir(run_dir, "analyse")
    check_output_path(out_dir, "--out", directory=True)
    study = run_study(run_dir)
    bar = Progress("analyse", unit="steps", live=not no_progress)
    with bar:
        bar.phase("reading the run")
        frame = read_results(run_dir)
        gradients = has_gradients(frame, study)
        if not gradients and not given_data:
            raise UsageError(
                f"{run_dir}: the run stored no gradients ([outputs] gradients = false), so "
                "only the given-data indices apply and --no-given-data leaves nothing to do"
            )
        files, lines, obj = _analyse(
            run_dir, out_dir, fmt, frame, study, bar, gradients=gradients,
            given_data=given_data, drop_mixed=drop_mixed, keep_clusters=keep_clusters,
            n_boot=n_boot, gd_boot=gd_boot, hsic_rows=hsic_rows,
            hsic_permutations=hsic_permutations, hsic_subsets=hsic_subsets, confidence=confidence,
        )  # fmt: skip
    obj["files"] = files
    if as_json:
        echo_json(obj)
        return
    for line in lines:
        typer.echo(line)
    typer.echo(f"wrote {', '.join(files.values())}")


def _analyse(run_dir, out_dir, fmt, frame, study, bar, *, gradients, given_data, drop_mixed,
             keep_clusters, n_boot, gd_boot, hsic_rows, hsic_permutations, hsic_subsets,
             confidence) -> tuple[dict, list, dict]:  # fmt: skip
    """The active subspace (mixed rows kept, and dropped beside it) and the given-data
    indices, each step reported to ``bar``; (files, lines, JSON object)."""
    from jaxvib.analysis.active import analyse_frame
    from jaxvib.analysis.given_data import given_data_frame
    from jaxvib.report.active import (
        active_json,
        active_lines,
        active_png,
        mixed_comparison,
        mixed_comparison_lines,
        write_active,
    )
    from jaxvib.report.given_data import (
        given_data_json,
        given_data_lines,
        given_data_png,
        write_analyse_record,
        write_given_data,
    )

    files, lines, obj = {}, [], {}
    res = gd = None
    n_steps = (2 if gradients else 0) + (1 if given_data else 0)
    try:
        if gradients:
            bar.step("active subspace and DGSM", 0, n_steps)
            res = analyse_frame(
                frame,
                study,
                directory=str(run_dir),
                keep_clusters=keep_clusters,
                keep_mixed=not drop_mixed,
                n_boot=n_boot,
                confidence=confidence,
            )
            table, eig = write_active(res, out_dir / f"active.{fmt}")
            png = active_png(res, out_dir / "active.png")
            files.update(inputs=str(table), eigenvalues=str(eig), png=str(png))
            obj = active_json(res, files)
            lines += active_lines(res)
            if not drop_mixed and res.n_mixed:
                # the default keeps mixed rows; the same statistics without them beside it
                bar.step("active subspace and DGSM without the mixed rows", 1, n_steps)
                alt = analyse_frame(
                    frame,
                    study,
                    directory=str(run_dir),
                    keep_clusters=keep_clusters,
                    keep_mixed=False,
                    n_boot=n_boot,
                    confidence=confidence,
                )
                obj["mixed_dropped"] = mixed_comparison(res, alt)
                lines += mixed_comparison_lines(res, alt)
        else:
            obj = {"directory": str(run_dir), "active": None}
            lines.append(
                f"{run_dir}: no gradients stored ([outputs] gradients = false): active "
                "subspace and DGSM skipped"
            )
        if given_data:
            bar.step("given-data indices (S1, delta, HSIC)", n_steps - 1, n_steps)
            gd = given_data_frame(
                frame,
                study,
                directory=str(run_dir),
                n_boot=gd_boot,
                confidence=confidence,
                hsic_rows=hsic_rows,
                hsic_permutations=hsic_permutations,
                hsic_subsets=hsic_subsets,
            )
            files["given_data"] = str(write_given_data(gd, out_dir / f"given_data.{fmt}"))
            files["given_data_png"] = str(given_data_png(gd, out_dir / "given_data.png"))
            obj["given_data"] = given_data_json(gd)
            lines += given_data_lines(gd)
        write_analyse_record(out_dir, study, res, gd, fmt=fmt)
    except OSError as exc:
        raise UsageError(f"{out_dir}: {exc}") from None
    bar.step("written", n_steps, n_steps)
    return files, lines, obj


def register(app: typer.Typer) -> None:
    app.command()(cli_errors(analyse))
