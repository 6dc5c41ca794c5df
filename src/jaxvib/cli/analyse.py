"""``jaxvib analyse RUN_DIR``: given-data indices (S1, Borgonovo's delta, HSIC) from a finished
run's rows, and active subspace, DGSM and linear shares from its stored gradients (no new
solves)."""

from typing import Annotated

import typer

from jaxvib.cli.common import (
    JsonFlag,
    NoProgress,
    OutDir,
    RunDir,
    TableFormat,
    UsageError,
    check_confidence,
    check_minimums,
    check_table_format,
    cli_errors,
    echo_json,
    echo_lines,
    run_analysis_out,
    writing_to,
)
from jaxvib.cli.progress import Progress


def analyse(
    run_dir: RunDir,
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
    fmt: TableFormat = "parquet",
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

    check_table_format(fmt)
    check_minimums(("--boot", n_boot, 0), ("--gd-boot", gd_boot, 2), ("--hsic-rows", hsic_rows, 4),
                   ("--hsic-permutations", hsic_permutations, 0),
                   ("--hsic-subsets", hsic_subsets, 1))  # fmt: skip
    check_confidence(confidence)
    if not run_dir.is_dir():
        raise UsageError(f"{run_dir}: no such run directory")
    out_dir = run_analysis_out(out, run_dir, "analyse")
    study = run_study(run_dir)
    with Progress("analyse", unit="steps", live=not no_progress) as bar:
        bar.phase("reading the run")
        frame = read_results(run_dir)
        gradients = has_gradients(frame, study)
        if not gradients and not given_data:
            raise UsageError(
                f"{run_dir}: the run stored no gradients ([outputs] gradients = false), so "
                "only the given-data indices apply and --no-given-data leaves nothing to do"
            )
        n_steps = (2 if gradients else 0) + (1 if given_data else 0)
        analysis = _Analysis(run_dir, out_dir, fmt, frame, study, bar, n_steps=n_steps)
        with writing_to(out_dir):
            active = given = None
            if gradients:
                active = analysis.active(keep_clusters=keep_clusters, drop_mixed=drop_mixed,
                                         n_boot=n_boot, confidence=confidence)  # fmt: skip
            else:
                analysis.no_gradients()
            if given_data:
                given = analysis.given_data(
                    n_boot=gd_boot, confidence=confidence, hsic_rows=hsic_rows,
                    hsic_permutations=hsic_permutations, hsic_subsets=hsic_subsets,
                )  # fmt: skip
            analysis.record(active, given)
    analysis.obj["files"] = analysis.files
    if as_json:
        echo_json(analysis.obj)
    else:
        echo_lines(analysis.lines, wrote=analysis.files.values())


class _Analysis:
    """The steps of ``jaxvib analyse`` on one run's rows, each reported to ``bar`` and adding
    what it wrote, the lines it prints and its JSON keys to ``files``, ``lines`` and ``obj``."""

    def __init__(self, run_dir, out_dir, fmt, frame, study, bar, *, n_steps: int):
        self.run_dir, self.out_dir, self.fmt = run_dir, out_dir, fmt
        self.frame, self.study, self.bar, self.n_steps = frame, study, bar, n_steps
        self.files: dict = {}
        self.lines: list = []
        self.obj: dict = {}

    def active(self, *, keep_clusters, drop_mixed, n_boot, confidence):
        """The active subspace and DGSM (mixed rows kept unless ``drop_mixed``, and then the
        same statistics without them beside it); its tables and figure."""
        from jaxvib.analysis.active import analyse_frame
        from jaxvib.report.active import (
            active_json,
            active_lines,
            active_png,
            mixed_comparison,
            mixed_comparison_lines,
            write_active,
        )

        def analysed(keep_mixed: bool):
            return analyse_frame(self.frame, self.study, directory=str(self.run_dir),
                                 keep_clusters=keep_clusters, keep_mixed=keep_mixed,
                                 n_boot=n_boot, confidence=confidence)  # fmt: skip

        self.bar.step("active subspace and DGSM", 0, self.n_steps)
        res = analysed(keep_mixed=not drop_mixed)
        table, eig = write_active(res, self.out_dir / f"active.{self.fmt}")
        png = active_png(res, self.out_dir / "active.png")
        self.files.update(inputs=str(table), eigenvalues=str(eig), png=str(png))
        self.obj = active_json(res, self.files)
        self.lines += active_lines(res)
        if not drop_mixed and res.n_mixed:
            # the default keeps mixed rows; the same statistics without them beside it
            self.bar.step("active subspace and DGSM without the mixed rows", 1, self.n_steps)
            alt = analysed(keep_mixed=False)
            self.obj["mixed_dropped"] = mixed_comparison(res, alt)
            self.lines += mixed_comparison_lines(res, alt)
        return res

    def no_gradients(self) -> None:
        """What is said where the run stored no gradients: the active subspace is skipped."""
        self.obj = {"directory": str(self.run_dir), "active": None}
        self.lines.append(
            f"{self.run_dir}: no gradients stored ([outputs] gradients = false): active "
            "subspace and DGSM skipped"
        )

    def given_data(self, **options):
        """The given-data indices (S1, Borgonovo's delta, HSIC), their table and figure."""
        from jaxvib.analysis.given_data import given_data_frame
        from jaxvib.report.given_data import (
            given_data_json,
            given_data_lines,
            given_data_png,
            write_given_data,
        )

        self.bar.step("given-data indices (S1, delta, HSIC)", self.n_steps - 1, self.n_steps)
        gd = given_data_frame(self.frame, self.study, directory=str(self.run_dir), **options)
        out = self.out_dir
        self.files["given_data"] = str(write_given_data(gd, out / f"given_data.{self.fmt}"))
        self.files["given_data_png"] = str(given_data_png(gd, out / "given_data.png"))
        self.obj["given_data"] = given_data_json(gd)
        self.lines += given_data_lines(gd)
        return gd

    def record(self, active, given) -> None:
        """The folder's ``record.json``, the last step."""
        from jaxvib.report.given_data import write_analyse_record

        write_analyse_record(self.out_dir, self.study, active, given, fmt=self.fmt)
        self.bar.step("written", self.n_steps, self.n_steps)


def register(app: typer.Typer) -> None:
    app.command()(cli_errors(analyse))
