"""``jaxvib sensitivity`` (Sobol + DGSM + linear shares of a study's MLRF), ``jaxvib shapley``
(Shapley effects, for dependent inputs), ``jaxvib morris`` (screening) and ``jaxvib gradient``
(dMLRF/dp and elasticities of every parameter at one design)."""

from __future__ import annotations

from pathlib import Path

import typer

from jaxvib.cli.common import (
    JSON_OPTION,
    MODEL_OPTION,
    PARAMS_OPTION,
    SET_OPTION,
    STUDY_ARGUMENT,
    UsageError,
    check_output_path,
    cli_errors,
    echo_json,
    load_parameters,
)

DEFAULT_N = 4096  # base rows: 4096 (d + 2) = 32768 MLRF evaluations for the default study


def register(app: typer.Typer) -> None:
    @app.command()
    @cli_errors
    def sensitivity(
        study_file: Path = STUDY_ARGUMENT,
        n: int = typer.Option(
            DEFAULT_N,
            "--n",
            "-n",
            help="Base rows N of the Saltelli design (N (d + 2) MLRF evaluations); a power "
            "of 2 keeps the Sobol sequence balanced.",
        ),
        target_halfwidth: float = typer.Option(
            None,
            "--target-halfwidth",
            help="Double N until every S1/ST CI half-width is below this (up to --max-n).",
        ),
        max_n: int = typer.Option(
            None, "--max-n", help="Largest N when growing (default 16 x --n)."
        ),
        bootstrap: int = typer.Option(1000, "--bootstrap", help="Bootstrap resamples."),
        confidence: float = typer.Option(0.95, "--confidence", help="CI level."),
        second_order: bool = typer.Option(
            False,
            "--second-order",
            help="Add the second-order indices S2 with CIs (Saltelli 2002: N (2d + 2) "
            "evaluations).",
        ),
        drop_mixed: bool = typer.Option(
            False,
            "--drop-mixed",
            help="Treat designs with status mixed as failed (default: they are used).",
        ),
        out: Path = typer.Option(
            None,
            "--out",
            "-o",
            help="Directory for sobol.parquet (default: <study output_dir>/sensitivity).",
        ),
        json_: bool = JSON_OPTION,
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
        from jaxvib.report.convergence import convergence_png, write_convergence
        from jaxvib.report.reliability import write_rows
        from jaxvib.report.sensitivity import study_json, study_lines, write_study_parquet
        from jaxvib.report.sobol_chart import sobol_png
        from jaxvib.study import load_study

        study = load_study(study_file)
        if n < 2:
            raise UsageError(f"--n must be >= 2; got {n}")
        if target_halfwidth is not None and not target_halfwidth > 0:
            raise UsageError(f"--target-halfwidth must be > 0; got {target_halfwidth}")
        if bootstrap < 10:
            raise UsageError(f"--bootstrap must be >= 10; got {bootstrap}")
        if max_n is None:
            max_n = 16 * n if target_halfwidth is not None else n
        if max_n < n:
            raise UsageError(f"--max-n ({max_n}) must be >= --n ({n})")
        out_dir = out if out is not None else Path(study.output_dir) / "sensitivity"
        check_output_path(out_dir, "--out", directory=True)
        per_row = (2 if second_order else 1) * len(study.varied) + 2
        typer.echo(
            f"study {study.source}: Sobol/DGSM of the MLRF over {', '.join(study.varied_names)}"
            f", N = {n} (x {per_row} evaluations)",
            err=True,
        )

        def step(r) -> None:
            typer.echo(f"  N = {r.n}: max CI half-width {r.max_halfwidth:.4f}", err=True)

        res = study_sensitivity(
            study,
            n=n,
            target_halfwidth=target_halfwidth,
            max_n=max_n,
            n_boot=bootstrap,
            confidence=confidence,
            on_step=step,
            second_order=second_order,
            keep_mixed=not drop_mixed,
        )
        if res.low_frame_warning:
            typer.echo(res.low_frame_warning, err=True)
        path = write_study_parquet(res, out_dir / "sobol.parquet", study)
        files = {"png": str(sobol_png(res.sobol, out_dir / "sobol.png"))}
        if second_order:
            files["second_order"] = str(
                write_rows(res.sobol.s2_rows(), out_dir / "sobol_s2.parquet", res.metadata())
            )
        if target_halfwidth is not None:
            files["convergence"] = str(
                write_convergence(res.steps, out_dir / "convergence.parquet", res.metadata())
            )
            files["convergence_png"] = str(
                convergence_png(res.steps, target_halfwidth, out_dir / "convergence.png")
            )
        if json_:
            echo_json({**study_json(res, path), "files": files})
            return
        for line in study_lines(res, path):
            typer.echo(line)
        if files:
            typer.echo(f"wrote {', '.join(files.values())}")

    @app.command()
    @cli_errors
    def shapley(
        study_file: Path = STUDY_ARGUMENT,
        permutations: int = typer.Option(
            2000,
            "--permutations",
            "-m",
            help="Random permutations M (each (d - 1) N_o N_i evaluations).",
        ),
        n_var: int = typer.Option(
            4000, "--n-var", help="Independent draws N_v for the output variance."
        ),
        outer: int = typer.Option(1, "--outer", help="Outer draws N_o per conditional cost."),
        inner: int = typer.Option(3, "--inner", help="Inner draws N_i per outer draw."),
        confidence: float = typer.Option(0.95, "--confidence", help="CI level."),
        drop_mixed: bool = typer.Option(
            False,
            "--drop-mixed",
            help="Treat designs with status mixed as failed (default: they are used).",
        ),
        out: Path = typer.Option(
            None,
            "--out",
            "-o",
            help="Directory for shapley.parquet and shapley.png (default: <study "
            "output_dir>/sensitivity).",
        ),
        json_: bool = JSON_OPTION,
    ) -> None:
        """Shapley effects of a study's MLRF, for correlated (or independent) inputs.

        Song, Nelson and Staum (2016) random-permutation estimator with exact conditional
        sampling from the study's Gaussian copula; the effects share Var(MLRF) among the
        inputs and sum to 1. CIs by the delta method over the permutations.

        Example: jaxvib shapley study.toml --permutations 2000 --n-var 4000
        """
        from jaxvib.analysis.shapley import study_shapley
        from jaxvib.report.reliability import write_rows
        from jaxvib.report.shapley import indices_png, shapley_json, shapley_lines
        from jaxvib.study import load_study

        study = load_study(study_file)
        for flag, value, low in (
            ("--permutations", permutations, 2),
            ("--n-var", n_var, 2),
            ("--outer", outer, 1),
            ("--inner", inner, 2),
        ):
            if value < low:
                raise UsageError(f"{flag} must be >= {low}; got {value}")
        if not 0.0 < confidence < 1.0:
            raise UsageError(f"--confidence must be in (0, 1); got {confidence}")
        d = len(study.varied)
        typer.echo(
            f"study {study.source}: Shapley effects of the MLRF over "
            f"{', '.join(study.varied_names)}, {n_var + permutations * (d - 1) * outer * inner} "
            "evaluations",
            err=True,
        )
        res = study_shapley(
            study,
            n_permutations=permutations,
            n_var=n_var,
            n_outer=outer,
            n_inner=inner,
            confidence=confidence,
            keep_mixed=not drop_mixed,
        )
        out_dir = out if out is not None else Path(study.output_dir) / "sensitivity"
        r = res.result
        files = {
            "table": str(
                write_rows(
                    res.to_frame().to_dict("records"), out_dir / "shapley.parquet", res.metadata()
                )
            ),
            "png": str(
                indices_png(
                    r.names,
                    r.effects,
                    r.ci,
                    out_dir / "shapley.png",
                    title=f"Shapley effects of the MLRF, {round(100 * confidence)}% CI",
                    label="Shapley effect",
                )
            ),
        }
        if json_:
            echo_json(shapley_json(res, files))
            return
        for line in shapley_lines(res):
            typer.echo(line)
        typer.echo(f"wrote {files['table']}, {files['png']}")

    @app.command()
    @cli_errors
    def morris(
        study_file: Path = STUDY_ARGUMENT,
        trajectories: int = typer.Option(
            200, "--trajectories", "-r", help="Trajectories r (r (d + 1) evaluations)."
        ),
        levels: int = typer.Option(4, "--levels", help="Grid levels p (even)."),
        bootstrap: int = typer.Option(1000, "--bootstrap", help="Bootstrap resamples of mu*."),
        confidence: float = typer.Option(0.95, "--confidence", help="CI level."),
        drop_mixed: bool = typer.Option(
            False,
            "--drop-mixed",
            help="Treat designs with status mixed as failed (default: they are used).",
        ),
        out: Path = typer.Option(
            None,
            "--out",
            "-o",
            help="Directory for morris.parquet and morris.png (default: <study "
            "output_dir>/sensitivity).",
        ),
        json_: bool = JSON_OPTION,
    ) -> None:
        """Morris screening of a study's MLRF, compared with its exact-gradient DGSM.

        Elementary effects along r one-at-a-time trajectories of a p-level grid (mu, mu*,
        sigma, a bootstrap interval of mu*), and at the same points the exact gradients'
        E|df/du| and DGSM, with their rank agreement.

        Example: jaxvib morris --trajectories 200 --levels 4
        """
        from jaxvib.analysis.morris import study_morris
        from jaxvib.report.morris import morris_json, morris_lines, morris_png
        from jaxvib.report.reliability import write_rows
        from jaxvib.study import load_study

        study = load_study(study_file)
        if trajectories < 2:
            raise UsageError(f"--trajectories must be >= 2; got {trajectories}")
        if levels < 2 or levels % 2:
            raise UsageError(f"--levels must be an even number >= 2; got {levels}")
        if bootstrap < 10:
            raise UsageError(f"--bootstrap must be >= 10; got {bootstrap}")
        if not 0.0 < confidence < 1.0:
            raise UsageError(f"--confidence must be in (0, 1); got {confidence}")
        typer.echo(
            f"study {study.source}: Morris screening of the MLRF over "
            f"{', '.join(study.varied_names)}, {trajectories * (len(study.varied) + 1)} "
            "evaluations",
            err=True,
        )
        res = study_morris(
            study,
            r=trajectories,
            levels=levels,
            n_boot=bootstrap,
            confidence=confidence,
            keep_mixed=not drop_mixed,
        )
        out_dir = out if out is not None else Path(study.output_dir) / "sensitivity"
        rows = res.to_frame().to_dict("records")
        files = {
            "table": str(write_rows(rows, out_dir / "morris.parquet", res.metadata())),
            "png": str(morris_png(res, out_dir / "morris.png")),
        }
        if json_:
            echo_json(morris_json(res, files))
            return
        for line in morris_lines(res):
            typer.echo(line)
        typer.echo(f"wrote {files['table']}, {files['png']}")

    @app.command()
    @cli_errors
    def gradient(
        formulation: str = typer.Option(
            None, "--formulation", "-f", help="One of the model's formulations (default: its own)."
        ),
        rule: str = typer.Option(
            None, "--rule", "-r", help="MLRF rule or preset name (default: the model's preset)."
        ),
        params: Path = PARAMS_OPTION,
        set_: list[str] = SET_OPTION,
        model: str = MODEL_OPTION,
        top: int = typer.Option(
            15, "--top", help="Show the N largest |elasticities| (0: all parameters)."
        ),
        fd: bool = typer.Option(
            False, "--fd", help="Add a central finite-difference check of every derivative."
        ),
        tornado: Path = typer.Option(
            None,
            "--tornado",
            help="Write a tornado chart of the top elasticities (PNG).",
            dir_okay=False,
        ),
        json_: bool = JSON_OPTION,
    ) -> None:
        """Gradient and elasticities of the MLRF at one design.

        dMLRF/dp (autodiff, exact eigenvalue derivative) and elasticities d ln f / d ln p of
        every parameter, ranked by |elasticity|.

        Example: jaxvib gradient --set NAME=VALUE --top 10 --fd --tornado tornado.png
        """
        from jaxvib.analysis.local import local_sensitivity
        from jaxvib.analysis.sweep import resolve_rule
        from jaxvib.evaluate import CLUSTER_RTOL
        from jaxvib.models import get_model
        from jaxvib.report.sensitivity import local_lines
        from jaxvib.report.tornado import tornado_chart

        mdl = get_model(model)
        formulation = mdl.check_formulation(formulation or mdl.formulation)
        mlrf_rule = resolve_rule(mdl, rule or mdl.default_preset)
        if top < 0:
            raise UsageError(f"--top must be >= 0; got {top}")
        if tornado is not None:
            check_output_path(tornado, "--tornado", suffixes=(".png",))
        pset = load_parameters(model, params, set_)
        res = local_sensitivity(mdl, pset, formulation=formulation, rule=mlrf_rule, fd=fd)
        if tornado is not None:
            tornado_chart(res, tornado, top=top or len(res.rows))
        if json_:
            obj = res.to_dict(top or None)
            obj["model"] = mdl.name
            obj["cluster_tolerance"] = CLUSTER_RTOL
            obj["tornado"] = str(tornado) if tornado is not None else None
            echo_json(obj)
            return
        for line in local_lines(res, top or None):
            typer.echo(line)
        if tornado is not None:
            typer.echo(f"wrote {tornado}")
