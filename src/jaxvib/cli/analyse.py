"""``jaxvib analyse RUN_DIR``: active subspace, DGSM and linear shares from the gradients a
finished run stored (no new solves)."""

from __future__ import annotations

from pathlib import Path

import typer

from jaxvib.cli.common import JSON_OPTION, UsageError, cli_errors, echo_json


def register(app: typer.Typer) -> None:
    @app.command()
    @cli_errors
    def analyse(
        run_dir: Path = typer.Argument(..., help="A results directory written by jaxvib run."),
        n_boot: int = typer.Option(500, "--boot", help="Bootstrap replicates (0: none)."),
        confidence: float = typer.Option(0.95, "--confidence", help="Interval level."),
        keep_clusters: bool = typer.Option(
            False,
            "--keep-clusters",
            help="Keep rows whose selected mode is in a cluster (mlrf_cluster > 1).",
        ),
        out: Path = typer.Option(
            None, "--out", "-o", help="Directory for the tables and PNG (default RUN_DIR_analysis)."
        ),
        fmt: str = typer.Option("parquet", "--format", help="Table format: parquet or csv."),
        as_json: bool = JSON_OPTION,
    ) -> None:
        """Active subspace, DGSM and linear shares of a finished run, from its stored gradients.

        Active subspace (eigenvalues, first direction, bootstrap intervals, sufficient-summary
        plot), DGSM and linear shares of a run's MLRF, from its stored gradients."""
        from jaxvib.analysis.active import analyse_run
        from jaxvib.report.active import active_json, active_lines, active_png, write_active

        if fmt not in ("parquet", "csv"):
            raise UsageError(f"--format must be parquet or csv; got {fmt!r}")
        if n_boot < 0:
            raise UsageError(f"--boot must be >= 0; got {n_boot}")
        if not 0.0 < confidence < 1.0:
            raise UsageError(f"--confidence must be in (0, 1); got {confidence}")
        res = analyse_run(
            run_dir, keep_clusters=keep_clusters, n_boot=n_boot, confidence=confidence
        )
        # outside the run directory: a run directory holds only what the store writes
        out_dir = out if out is not None else run_dir.with_name(run_dir.name + "_analysis")
        try:
            table, eig = write_active(res, out_dir / f"active.{fmt}")
            png = active_png(res, out_dir / "active.png")
        except OSError as exc:
            raise UsageError(f"{out_dir}: {exc}") from None
        files = {"inputs": str(table), "eigenvalues": str(eig), "png": str(png)}
        if as_json:
            echo_json(active_json(res, files))
            return
        for line in active_lines(res):
            typer.echo(line)
        typer.echo(f"wrote {table}, {eig}, {png}")
