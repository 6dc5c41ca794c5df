"""``jaxvib run`` and ``jaxvib summary``: run (or resume, or grow) a study, summarise one."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from jaxvib.cli.common import STUDY_ARGUMENT, UsageError, cli_errors, echo_json


class _Bar:
    """A rich progress bar on stderr. On a terminal it redraws in place; into a log (not a
    TTY) rich draws nothing live and the bar prints once, at the end: no ``\\r`` in logs."""

    def __init__(self, total: int, note: str, enabled: bool):
        self.progress = None
        if not enabled or total <= 0:
            return
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeRemainingColumn,
        )

        self.progress = Progress(
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("samples  {task.fields[rate]}{task.fields[note]}"),
            TimeRemainingColumn(),
            console=Console(stderr=True),
        )
        self.task = self.progress.add_task("run", total=total, rate="", note=note)
        self.t0 = time.perf_counter()
        self.progress.start()

    def __call__(self, record: dict, done: int, total: int) -> None:
        if self.progress is not None:
            elapsed = time.perf_counter() - self.t0
            rate = f"{done / elapsed:.0f} samples/s" if elapsed > 0 else ""
            self.progress.update(self.task, completed=done, rate=rate)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()


def _rule_line(study) -> str:
    """``name = text, formulation F`` of a study's MLRF rule (a preset shows its meaning)."""
    from jaxvib.mlrf import parse_rule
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
        no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar."),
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
    ) -> None:
        """Run a study (or resume or grow it in the same directory) and print its summary."""
        from jaxvib.analysis.summary import check_threshold
        from jaxvib.driver import run_study
        from jaxvib.report.summary import format_summary, summarize_directory
        from jaxvib.study import load_study

        check_threshold(below)
        if connect_timeout <= 0:
            raise UsageError(f"--connect-timeout must be > 0 s; got {connect_timeout}")
        study = load_study(study_file)
        changes = {}
        if n_samples is not None:
            changes["n_samples"] = n_samples
        if chunk_size is not None:
            changes["chunk_size"] = chunk_size
        out_dir = out if out is not None else Path(study.output_dir)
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
        bar: _Bar | None = None

        def progress(record, done, total):
            nonlocal bar
            if bar is None:
                bar = _Bar(total, "", not no_progress)
            bar(record, done, total)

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
        finally:
            if bar is not None:
                bar.close()
        rate, cores = info["samples_per_s"], info["cores_used"]
        typer.echo(
            f"computed {info['computed']} chunk(s), kept {info['skipped']} in "
            f"{info['seconds']:.1f} s"
            + (f" ({rate:.0f} samples/s, {cores:.2f} cores)" if rate else "")
            + f" on {info['executor']}",
            err=True,
        )
        result = summarize_directory(out_dir, below=below)
        for line in result.get("warnings", []):
            typer.echo(f"warning: {line}", err=True)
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

        Statistics use the ok and mixed rows (the others are counted by status); --hist
        writes a histogram."""
        from jaxvib.analysis.summary import check_threshold
        from jaxvib.report.summary import format_summary, summarize_directory

        check_threshold(below)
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
        for line in result["warnings"]:
            typer.echo(f"warning: {line}", err=True)
        if as_json:
            echo_json(result)
        else:
            typer.echo(format_summary(result))
        if result["damaged_parts"]:
            raise typer.Exit(code=1)
