"""``jaxvib run`` and ``jaxvib summary``: run (or resume) a Monte-Carlo study, summarise one."""

from __future__ import annotations

from pathlib import Path

import typer

from jaxvib.cli.common import STUDY_ARGUMENT, UsageError, cli_errors, echo_json


def register(app: typer.Typer) -> None:
    @app.command()
    @cli_errors
    def run(
        study_file: Path = STUDY_ARGUMENT,
        out: Path = typer.Option(
            None, "--out", "-o", help="Output directory (default: the study's output_dir)."
        ),
        n_samples: int = typer.Option(None, "--n-samples", "-n", help="Override n_samples."),
        chunk_size: int = typer.Option(None, "--chunk-size", "-c", help="Override chunk_size."),
        below: float = typer.Option(
            None, "--below", help="Also report P(MLRF < X Hz) with a 95 % Wilson interval."
        ),
        no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar."),
        workers: int = typer.Option(
            None,
            "--workers",
            "-w",
            help="Run on a local Dask cluster of N worker processes (loopback; 0: one per "
            "core). Same rows as without it.",
        ),
        scheduler: str = typer.Option(
            None,
            "--scheduler",
            help="Run on the Dask cluster of this scheduler (e.g. tcp://HOST:8786); its "
            "workers must see --out at the same path and run the same jaxvib.",
        ),
    ) -> None:
        """Run a study (or resume it in the same directory) and print its MLRF summary."""
        from jaxvib.engine import run_study
        from jaxvib.study import load_study
        from jaxvib.summary import format_summary, summarize_directory

        study = load_study(study_file)
        changes = {}
        if n_samples is not None:
            changes["n_samples"] = n_samples
        if chunk_size is not None:
            changes["chunk_size"] = chunk_size
        if changes:
            study = study.replace(**changes)
        for note in study.notes():
            typer.echo(f"note: {note}", err=True)
        out_dir = out if out is not None else Path(study.output_dir)
        typer.echo(
            f"study {study.source}: {study.n_samples} samples of {', '.join(study.varied_names)}"
            f" ({study.design}, seed {study.seed}) -> {out_dir}",
            err=True,
        )
        try:
            if workers is None and scheduler is None:
                info = run_study(study, out_dir, progress=not no_progress)
            else:
                from jaxvib.distributed import run_study_distributed

                info = run_study_distributed(
                    study, out_dir, workers=workers, scheduler=scheduler, progress=not no_progress
                )
        except OSError as exc:  # a directory or part that cannot be written or moved
            raise UsageError(f"{out_dir}: {exc}") from None
        rate = info["samples_per_s"]
        typer.echo(
            f"computed {info['computed']} chunk(s), kept {info['skipped']} in {info['seconds']:.1f}"
            " s"
            + (f" ({rate:.0f} samples/s)" if rate else "")
            + (
                f" on {info['workers']} Dask worker(s) at {info['scheduler']}"
                if "workers" in info
                else ""
            ),
            err=True,
        )
        typer.echo(format_summary(summarize_directory(out_dir, below=below)))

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
    ) -> None:
        """N, failures, MLRF mean, sd, quantiles, P(MLRF < X) and a histogram of a study."""
        from jaxvib.summary import format_summary, summarize_directory

        if not directory.is_dir():
            raise ValueError(f"{directory}: no such results directory")
        if not 0.0 < confidence < 1.0:
            raise ValueError(f"--confidence must be in (0, 1); got {confidence}")
        result = summarize_directory(directory, below=below, confidence=confidence, hist=hist)
        if as_json:
            echo_json(result)
        else:
            typer.echo(format_summary(result))
