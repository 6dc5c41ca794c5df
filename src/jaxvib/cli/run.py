"""``jaxvib run``, ``jaxvib summary`` and ``jaxvib report``: run (or resume, or grow) a study,
summarise one, write its HTML report."""

from pathlib import Path
from typing import Annotated

import typer

from jaxvib.cli.common import (
    WAIT_TIMEOUT_S,
    JsonFlag,
    NoProgress,
    RunDir,
    UsageError,
    WaitTimeout,
    check_confidence,
    check_output_path,
    check_positive_finite,
    check_wait_timeout,
    cli_errors,
    echo_json,
    echo_warnings,
    make_parents,
    writing_to,
)
from jaxvib.cli.progress import Progress
from jaxvib.models import DEFAULT_MODEL, MODELS, get_model


def _rule_line(study) -> str:
    """``name = text, formulation F`` of a study's MLRF rule (a preset shows its meaning)."""
    from jaxvib.core.mlrf import parse_rule

    rule = parse_rule(study.rule, get_model(study.model))
    named = rule.text if rule.name == rule.text else f"{rule.name} = {rule.text}"
    return f"{named}, formulation {study.formulation}"


def _study_of(study_file: Path | None, model: str | None):
    """The study file, or without one the built-in study of ``model`` (the default model's
    when None); a study file of another model than ``model`` is refused."""
    from jaxvib.study import default_study, load_study

    if model is not None:
        try:
            get_model(model)
        except ValueError as exc:
            raise UsageError(f"--model: {exc}") from None
    if study_file is None:
        return default_study(model)
    study = load_study(study_file)
    if model is not None and study.model != model:
        raise UsageError(
            f"--model {model}: {study_file} is a study of model {study.model!r} (a study file "
            f"names its model); give a study of {model}, or leave --model out"
        )
    return study


# the run options as a person types them, for check_options' messages
_OPTIONS = {"executor": "--executor", "processes": "--processes (-j)", "workers": "--workers",
            "scheduler": "--scheduler", "connect_timeout": "--connect-timeout"}  # fmt: skip


def run(
    study_file: Annotated[
        Path | None,
        typer.Argument(
            help="Study file (TOML); it names its model. Without one: the built-in study of "
            f"--model (default: {DEFAULT_MODEL}).",
            dir_okay=False,
        ),
    ] = None,
    model: Annotated[
        str | None,
        typer.Option(
            "--model",
            help=f"Registered model ({', '.join(MODELS)}) whose built-in study runs when no "
            "study file is given; with a study file it must be the model the file names.",
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="Output directory (default: the study's output_dir)."),
    ] = None,
    n_samples: Annotated[
        int | None,
        typer.Option("--n-samples", "-n", help="Override n_samples (a larger one grows a run)."),
    ] = None,
    chunk_size: Annotated[
        int | None, typer.Option("--chunk-size", "-c", help="Override chunk_size.")
    ] = None,
    below: Annotated[
        float | None,
        typer.Option("--below", help="Also report P(MLRF < X Hz) with a 95 % Wilson interval."),
    ] = None,
    no_progress: NoProgress = False,
    executor: Annotated[
        str,
        typer.Option(
            "--executor",
            help="auto (in-process on one JAX device per core; a local process pool for >= "
            "65536 samples where JAXVIB_CPU_DEVICES=1), inprocess, or pool. Same rows in "
            "every case.",
        ),
    ] = "auto",
    processes: Annotated[
        int | None,
        typer.Option(
            "--processes", "-j", help="Worker processes of the local pool (default: cores)."
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            "-w",
            help="Run on a local Dask cluster of N worker processes (needs jaxvib\\[dask]; "
            "0: one per core). Same rows as without it.",
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Run on the Dask cluster of this scheduler (e.g. tcp://HOST:8786); its "
            "workers must see --out at the same path and run the same jaxvib.",
        ),
    ] = None,
    connect_timeout: Annotated[
        float,
        typer.Option(
            "--connect-timeout",
            help="Seconds to wait for a Dask scheduler to answer (at most 3600).",
        ),
    ] = 5.0,
    wait: Annotated[
        bool,
        typer.Option("--wait", help="Wait for another run on --out to finish instead of refusing."),
    ] = False,
    wait_timeout: WaitTimeout = WAIT_TIMEOUT_S,
    as_json: JsonFlag = False,
) -> None:
    """Run a study (or resume or grow it in the same directory) and print its summary."""
    from jaxvib.driver.executors import check_options
    from jaxvib.estimators.summary import check_threshold
    from jaxvib.jaxsetup import load_lapack_pointers
    from jaxvib.report.summary import format_summary, summarize_directory

    check_positive_finite(below, "--below", "Hz")
    check_threshold(below)
    check_wait_timeout(wait_timeout)
    check_options(
        executor, processes=processes, workers=workers, scheduler=scheduler,
        connect_timeout=connect_timeout, names=_OPTIONS,
    )  # fmt: skip
    study = _study_of(study_file, model)
    study, out_dir = _with_overrides(study, out=out, n_samples=n_samples, chunk_size=chunk_size)
    _announce(study, out_dir)
    bar = Progress("run", unit="samples", live=not no_progress)
    load_lapack_pointers()  # the study is read and checked: now the process starts computing
    with bar:
        info = _computed(study, out_dir, bar, executor=executor, processes=processes,
                         workers=workers, scheduler=scheduler, connect_timeout=connect_timeout,
                         wait=wait, lock_timeout=wait_timeout)  # fmt: skip
        bar.phase("reading the summary")
        result = summarize_directory(out_dir, below=below)
    echo_warnings(result.warnings)
    if as_json:  # the run's own record beside the summary of its directory
        echo_json({**result.to_dict(), "run": info.to_dict()})
        return
    typer.echo(format_summary(result))


def _with_overrides(study, *, out: Path | None, n_samples: int | None, chunk_size: int | None):
    """``study`` with the command line's --n-samples, --chunk-size and output folder (--out,
    else the study's output_dir, checked writable); (study, output folder)."""
    changes = {}
    if n_samples is not None:
        changes["n_samples"] = n_samples
    if chunk_size is not None:
        changes["chunk_size"] = chunk_size
    out_dir = out if out is not None else Path(study.output_dir)
    check_output_path(out_dir, "--out", directory=True)
    changes["output_dir"] = str(out_dir)
    return study.replace(**changes), out_dir


def _announce(study, out_dir: Path) -> None:
    """The study's notes, what runs where and the MLRF rule, on stderr before any work."""
    for note in study.notes():
        typer.echo(f"note: {note}", err=True)
    typer.echo(
        f"study {study.source}: {study.n_samples} samples of {', '.join(study.varied_names)}"
        f" ({study.design}, seed {study.seed}) -> {out_dir}",
        err=True,
    )
    typer.echo(f"MLRF rule {_rule_line(study)}", err=True)


def _computed(study, out_dir: Path, bar: Progress, **options):
    """Run (or resume, or grow) ``study`` in ``out_dir`` with the executor ``options``, each
    chunk counted on ``bar``; the run's record (:class:`jaxvib.driver.RunResult`)."""
    from jaxvib.driver import run_study

    def progress(record, done, total):
        bar.step("computing", done, total)  # the first chunk's step ends the compile phase

    # the first chunk's evaluation includes the compile (or the cached programs' load and
    # check) and the sampler's imports: a compiling phase (no rate)
    bar.phase("compiling or loading, and computing the first chunk")
    with writing_to(out_dir):  # a directory or part that cannot be written or moved
        info = run_study(
            study,
            out_dir,
            **options,
            progress=progress,
            warn=lambda line: echo_warnings([line]),
            inform=lambda line: typer.echo(f"note: {line}", err=True),
        )
    bar.detail = (
        f"computed {info.computed} chunk(s), kept {info.skipped}, "
        f"{info.cores_used:.2f} cores on {info.executor}"
    )
    return info


def summary(
    directory: RunDir,
    below: Annotated[
        float | None,
        typer.Option("--below", help="Report P(MLRF < X Hz) with a Wilson confidence interval."),
    ] = None,
    confidence: Annotated[
        float, typer.Option("--confidence", help="Level of that interval.")
    ] = 0.95,
    as_json: JsonFlag = False,
    hist: Annotated[Path | None, typer.Option("--hist", help="Write a histogram PNG here.")] = None,
    exclude_damaged: Annotated[
        bool,
        typer.Option(
            "--exclude-damaged",
            help="Leave damaged parts out with a warning (complete: false) instead of failing.",
        ),
    ] = False,
    show_study: Annotated[
        bool,
        typer.Option("--study", help="Print the study TOML that made the run, and nothing else."),
    ] = False,
) -> None:
    """Verified summary of a results directory: statuses, MLRF statistics, P(MLRF < X).

    Statistics use the usable rows (ok and mixed; the others are counted by status);
    --hist writes a histogram."""
    from jaxvib.estimators.summary import check_threshold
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
    check_confidence(confidence)
    result = summarize_directory(
        directory,
        below=below,
        confidence=confidence,
        hist=hist,
        on_damage="exclude" if exclude_damaged else "raise",
    )
    echo_warnings(result.warnings)
    if as_json:
        echo_json(result.to_dict())
    else:
        typer.echo(format_summary(result))
    if result.damaged_parts:
        raise typer.Exit(code=1)


def report(
    directory: RunDir,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", "-o", help="HTML file (default: DIR_report.html beside the run DIR)."
        ),
    ] = None,
    below: Annotated[
        float | None,
        typer.Option("--below", help="Also report P(MLRF < X Hz) with a Wilson interval."),
    ] = None,
    as_json: JsonFlag = False,
) -> None:
    """Write one self-contained HTML page of a run and of its analyses.

    The study (file, hash, inputs), the MLRF distribution, and one section per analysis
    recorded beside the run (DIR_analyses/<command>/record.json): its figures, one table with
    units and intervals and its headline. Figures are embedded; no link is followed."""
    from jaxvib.report.html import write_report
    from jaxvib.store.layout import report_path

    check_positive_finite(below, "--below", "Hz")
    if not directory.is_dir():  # before --out, whose default is named after it
        raise UsageError(f"{directory}: no such results directory")
    path = out if out is not None else report_path(directory)
    make_parents(check_output_path(path, "--out", suffixes=(".html",)))
    with Progress("report") as bar:
        bar.phase("reading the run and its analyses' records, drawing the histogram")
        written = write_report(directory, path, below=below)
    echo_warnings(written.skipped, prefix="skipped ")
    if as_json:
        echo_json(
            {
                "report": str(written.path),
                "directory": str(directory),
                "summary": written.summary.to_dict(),
                "analyses": [str(folder) for folder in written.analyses],
                "skipped": list(written.skipped),
            }
        )
        return
    typer.echo(f"wrote {written.path}")


def register(app: typer.Typer) -> None:
    for command in (run, summary, report):
        app.command()(cli_errors(command))
