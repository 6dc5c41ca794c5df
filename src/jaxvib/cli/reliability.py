"""``jaxvib reliability``: P(MLRF < F) or P(MLRF > F) by Monte Carlo, FORM and importance
sampling, with the solver calls each used."""

from __future__ import annotations

from pathlib import Path

import typer

from jaxvib.cli.common import JSON_OPTION, STUDY_ARGUMENT, UsageError, cli_errors, echo_json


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


def register(app: typer.Typer) -> None:
    @app.command()
    @cli_errors
    def reliability(
        study_file: Path = STUDY_ARGUMENT,
        below: list[float] = typer.Option(
            [], "--below", help="Threshold F (Hz): P(MLRF < F); repeatable."
        ),
        above: list[float] = typer.Option(
            [], "--above", help="Threshold F (Hz): P(MLRF > F); repeatable."
        ),
        targets: str = typer.Option(
            "1e-1,1e-2,1e-4",
            "--targets",
            help="Without --below/--above: choose one threshold (below) per target P, from the "
            "MC quantile where MC has >= 50 hits, else by inverse FORM.",
        ),
        n_mc: int = typer.Option(20000, "--mc", help="Monte-Carlo samples (0: skip MC)."),
        n_is: int = typer.Option(
            2000, "--is", help="Importance samples per threshold (0: skip IS)."
        ),
        seed: int = typer.Option(None, "--seed", help="MC/IS seed (default: the study's)."),
        out: Path = typer.Option(
            Path("runs/reliability"), "--out", "-o", help="Directory for the table and PNG."
        ),
        fmt: str = typer.Option("parquet", "--format", help="Table format: parquet or csv."),
        as_json: bool = JSON_OPTION,
    ) -> None:
        """Reliability of the MLRF by Monte Carlo, FORM and importance sampling.

        Reliability of the MLRF: Monte Carlo (Wilson CI), FORM (iHL-RF design point, beta,
        importance factors) and importance sampling at the design point (its own CI)."""
        from jaxvib.analysis.reliability import reliability as run
        from jaxvib.report.reliability import (
            reliability_json,
            reliability_lines,
            reliability_png,
            write_reliability,
        )
        from jaxvib.study import load_study

        if below and above:
            raise UsageError("give --below or --above, not both (one direction per run)")
        if fmt not in ("parquet", "csv"):
            raise UsageError(f"--format must be parquet or csv; got {fmt!r}")
        if n_mc < 0 or n_is < 0:
            raise UsageError(f"--mc and --is must be >= 0; got {n_mc}, {n_is}")
        direction = "above" if above else "below"
        thresholds = list(above or below)
        for f in thresholds:
            if not f > 0.0:
                raise UsageError(f"--{direction}: a threshold must be > 0 Hz; got {f}")
        chosen = [] if thresholds else _targets(targets)
        study = load_study(study_file)
        res = run(
            study,
            thresholds=thresholds,
            direction=direction,
            targets=chosen,
            n_mc=n_mc,
            n_is=n_is,
            seed=seed,
        )
        try:
            table, alpha = write_reliability(res, out / f"reliability.{fmt}")
            png = reliability_png(res, out / "reliability.png")
        except OSError as exc:
            raise UsageError(f"{out}: {exc}") from None
        files = {"table": str(table), "importance": str(alpha), "png": str(png)}
        if as_json:
            echo_json(reliability_json(res, files))
            return
        for line in reliability_lines(res):
            typer.echo(line)
        typer.echo(f"wrote {table}, {alpha}, {png}")
