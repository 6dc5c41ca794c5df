"""``jaxvib run``, ``jaxvib summary`` and ``jaxvib report``: run (or resume, or grow) a study,
summarise one, write its HTML report."""

from __future__ import annotations

from pathlib import Path

import typer

from jaxvib.cli.common import (
    JSON_OPTION,
    STUDY_ARGUMENT,
    UsageError,
    check_output_path,
    check_positive_finite,
    cli_errors,
    echo_json,
)
from jaxvib.cli.progress import Progress


def _rule_line(study) -> str:
    """``name = text, formulation F`` of a study's MLRF rule (a preset shows its meaning)."""
    from jaxvib.core.mlrf import parse_rule
    from jaxvib.models import get_model

    rule = parse_rule(study.rule, get_model(study.model))
    named = rule.text if rule.name == rule.text else f"{rule.name} = {rule.text}"
    return f"{named}, formulation {study.formulation}"


def register(app: typer.Typer) -> None:
    @app.command()
    @cli_errors
    def run(
        study_file: Path = STUDY_ARGUMENT,
        out: Path = typer.Option(
            None, "--out", "-o", help="Output directory (default: the study's output_dir)."
        ),
        n_samples: int = typer.Option(
            None, "--n-samples", "-n", help="Override n_samples (a larger one grows a run)."
        ),
        chunk_size: int = typer.Option(None, "--chunk-size", "-c", help="Override chunk_size."),
        below: float = typer.Option(
            None, "--below", help="Also report P(MLRF < X Hz) with a 95 % Wilson interval."
        ),
        no_progress: bool = typer.Option(
            False, "--no-progress", help="No live progress line (the final line stays)."
        ),
        executor: str = typer.Option(
            "auto",
            "--executor",
            help="auto (in-process on one JAX device per core; a local process pool for >= "
            "65536 samples where JAXVIB_CPU_DEVICES=1), inprocess, or pool. Same rows in "
            "every case.",
        ),
        processes: int = typer.Option(
            None, "--processes", "-j", help="Worker processes of the local pool (default: cores)."
        ),
        workers: int = typer.Option(
            None,
            "--workers",
            "-w",
            help="Run on a local Dask cluster of N worker processes (needs jaxvib[dask]; "
            "0: one per core). Same rows as without it.",
        ),
        scheduler: str = typer.Option(
            None,
            "--scheduler",
            help="Run on the Dask cluster of this scheduler (e.g. tcp://HOST:8786); its "
            "workers must see --out at the same path and run the same jaxvib.",
        ),
        connect_timeout: float = typer.Option(
            5.0, "--connect-timeout", help="Seconds to wait for a Dask scheduler to answer."
        ),
        wait: bool = typer.Option(
            False, "--wait", help="Wait for another run on --out to finish instead of refusing."
        ),
        as_json: bool = JSON_OPTION,
    ) -> None:
        """Run a study (or resume or grow it in the same directory) and print its summary."""
        from jaxvib.analysis.summary import check_threshold
        from jaxvib.driver import run_study
        from jaxvib.report.summary import format_summary, summarize_directory
        from jaxvib.study import load_study

        check_positive_finite(below, "--below", "Hz")
        check_threshold(below)
        check_positive_finite(connect_timeout, "--connect-timeout", "s")
        study = load_study(study_file)
        changes = {}
        if n_samples is not None:
            changes["n_samples"] = n_samples
        if chunk_size is not None:
            changes["chunk_size"] = chunk_size
        out_dir = out if out is not None else Path(study.output_dir)
        check_output_path(out_dir, "--out", directory=True)
        changes["output_dir"] = str(out_dir)
        study = study.replace(**changes)
        for note in study.notes():
            typer.echo(f"note: {note}", err=True)
        typer.echo(
            f"study {study.source}: {study.n_samples} samples of {', '.join(study.varied_names)}"
            f" ({study.design}, seed {study.seed}) -> {out_dir}",
            err=True,
        )
        typer.echo(f"MLRF rule {_rule_line(study)}", err=True)
        bar = Progress("run", unit="samples", live=not no_progress)

        def progress(record, done, total):
            bar.phase("computing")
            bar.update(done, total)

        with bar:
            # the first chunk's evaluation includes the compile, so the line says both
            bar.phase("compiling and computing the first chunk")
            try:
                info = run_study(
                    study,
                    out_dir,
                    executor=executor,
                    processes=processes,
                    workers=workers,
                    scheduler=scheduler,
                    connect_timeout=connect_timeout,
                    wait=wait,
                    progress=progress,
                    warn=lambda line: typer.echo(f"warning: {line}", err=True),
                    inform=lambda line: typer.echo(f"note: {line}", err=True),
                )
            except OSError as exc:  # a directory or part that cannot be written or moved
                raise UsageError(f"{out_dir}: {exc}") from None
            bar.detail = (
                f"computed {info.computed} chunk(s), kept {info.skipped}, "
                f"{info.cores_used:.2f} cores on {info.executor}"
            )
            bar.phase("reading the summary")
            result = summarize_directory(out_dir, below=below)
        for line in result.warnings:
            typer.echo(f"warning: {line}", err=True)
        if as_json:  # the run's own record beside the summary of its directory
            echo_json({**result.to_dict(), "run": info.to_dict()})
            return
        typer.echo(format_summary(result))

    @app.command()
    @cli_errors
    def summary(
        directory: Path = typer.Argument(..., help="A results directory written by jaxvib run."),
        below: float = typer.Option(
            None, "--below", help="Report P(MLRF < X Hz) with a Wilson confidence interval."
        ),
        confidence: float = typer.Option(0.95, "--confidence", help="Level of that interval."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
        hist: Path = typer.Option(None, "--hist", help="Write a histogram PNG here."),
        exclude_damaged: bool = typer.Option(
            False,
            "--exclude-damaged",
            help="Leave damaged parts out with a warning (complete: false) instead of failing.",
        ),
        show_study: bool = typer.Option(
            False, "--study", help="Print the study TOML that made the run, and nothing else."
        ),
    ) -> None:
        """Verified summary of a results directory: statuses, MLRF statistics, P(MLRF < X).

        Statistics use the usable rows (ok and mixed; the others are counted by status);
        --hist writes a histogram."""
        from jaxvib.analysis.summary import check_threshold
        from jaxvib.report.summary import format_summary, summarize_directory

        check_positive_finite(below, "--below", "Hz")
        check_threshold(below)
        if hist is not None:
            check_output_path(hist, "--hist", suffixes=(".png",))
        if not directory.is_dir():
            raise ValueError(f"{directory}: no such results directory")
        if show_study:
            from jaxvib.store import read_study_text

            text = read_study_text(directory)
            if text is None:
                raise ValueError(f"{directory}: no readable manifest with the study")
            typer.echo(text, nl=False)
            return
        if not 0.0 < confidence < 1.0:
            raise ValueError(f"--confidence must be in (0, 1); got {confidence}")
        result = summarize_directory(
            directory,
            below=below,
            confidence=confidence,
            hist=hist,
            on_damage="exclude" if exclude_damaged else "raise",
        )
        for line in result.warnings:
            typer.echo(f"warning: {line}", err=True)
        if as_json:
            echo_json(result.to_dict())
        else:
            typer.echo(format_summary(result))
        if result.damaged_parts:
            raise typer.Exit(code=1)

    @app.command()
    @cli_errors
    def report(
        directory: Path = typer.Argument(..., help="A results directory written by jaxvib run."),
        out: Path = typer.Option(
            None, "--out", "-o", help="HTML file (default: RUN_DIR_report.html beside the run)."
        ),
        below: float = typer.Option(
            None, "--below", help="Also report P(MLRF < X Hz) with a Wilson interval."
        ),
    ) -> None:
        """Write one self-contained HTML page of a run and of its analyses.

        Summary, histogram, the sensitivity and tornado of the run's gradients, and every
        figure and table the analyses next to the run wrote (figures embedded as PNG)."""
        from jaxvib.report.html import write_report

        check_positive_finite(below, "--below", "Hz")
        path = out if out is not None else directory.with_name(directory.name + "_report.html")
        check_output_path(path, "--out", suffixes=(".html",))
        if not directory.is_dir():
            raise ValueError(f"{directory}: no such results directory")
        with Progress("report") as bar:
            bar.phase("reading the run and its analyses, drawing the figures")
            written = write_report(directory, path, below=below)
        typer.echo(f"wrote {written}")
