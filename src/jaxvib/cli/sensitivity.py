"""``jaxvib sensitivity`` (Sobol + DGSM + linear shares of a study's MLRF) and ``jaxvib
gradient`` (dMLRF/dp and elasticities of every parameter at one design)."""

from __future__ import annotations

import math
from pathlib import Path

import typer

from jaxvib.cli.common import (
    JSON_OPTION,
    MODEL_OPTION,
    PARAMS_OPTION,
    SET_OPTION,
    STUDY_ARGUMENT,
    UsageError,
    cli_errors,
    echo_json,
    load_parameters,
)
from jaxvib.cli.modes import RULE_HELP
from jaxvib.mlrf import DEFAULT_RULE

NEGLIGIBLE_ELASTICITY = 1e-8  # FD rounding noise of an elasticity at h = 1e-5 |p| is ~1e-10
DEFAULT_N = 4096  # base rows: 4096 (d + 2) = 32768 MLRF evaluations for the default study


def _json_report(res, out_path: Path | None) -> dict:
    meta = res.metadata()
    per = {}
    for row in res.rows():
        per[row["parameter"]] = {
            "distribution": row["distribution"],
            "S1": {"value": row["S1"], "ci": [row["S1_lo"], row["S1_hi"]]},
            "ST": {"value": row["ST"], "ci": [row["ST_lo"], row["ST_hi"]]},
            "dgsm_nu": row["dgsm_nu"],
            "dgsm_bound": row["dgsm_bound"],
            "linear_share": row["linear_share"],
        }
    return {
        "parameters": per,
        "n": res.sobol.n,
        "n_evaluations": res.n_evaluations,
        "n_failed": res.n_failed,
        "seed": res.seed,
        "sequence": res.sequence,
        "study_hash": res.study_hash,
        "confidence": res.sobol.confidence,
        "n_boot": res.sobol.n_boot,
        "mlrf_mean_hz": res.sobol.mean,
        "mlrf_variance_hz2": res.sobol.variance,
        "max_halfwidth": res.sobol.max_halfwidth,
        "converged": res.converged,
        "target_halfwidth": res.target_halfwidth,
        "mlrf_labels_at_A": res.labels,
        "estimators": meta["estimators"],
        "parquet": str(out_path) if out_path is not None else None,
    }


def _print_report(res, out_path: Path | None) -> None:
    s = res.sobol
    pct = round(100 * s.confidence)
    typer.echo(
        f"MLRF over N = {s.n} base rows ({res.n_evaluations} evaluations, {res.sequence} "
        f"design, seed {res.seed}): mean {s.mean:.4f} Hz, variance {s.variance:.4f} Hz^2"
    )
    typer.echo(
        f"{'parameter':<10} {'S1':>7} {f'[{pct}% CI]':>17}  {'ST':>7} {f'[{pct}% CI]':>17}  "
        f"{'DGSM bound':>10}  {'linear':>7}"
    )
    for r in res.rows():
        bound = f"{r['dgsm_bound']:10.4f}" if math.isfinite(r["dgsm_bound"]) else f"{'n/a':>10}"
        typer.echo(
            f"{r['parameter']:<10} {r['S1']:7.4f} [{r['S1_lo']:7.4f},{r['S1_hi']:7.4f}]  "
            f"{r['ST']:7.4f} [{r['ST_lo']:7.4f},{r['ST_hi']:7.4f}]  {bound}  "
            f"{r['linear_share']:7.4f}"
        )
    typer.echo(
        f"sum S1 = {float(s.s1.sum()):.4f}, sum linear = {float(res.dgsm.linear_share.sum()):.4f};"
        f" max CI half-width {s.max_halfwidth:.4f}"
        + (
            f" (target {res.target_halfwidth}: {'reached' if res.converged else 'NOT reached'})"
            if res.target_halfwidth is not None
            else ""
        )
    )
    if s.n_dropped:
        typer.echo(f"{s.n_dropped} base rows dropped (a failed design among their evaluations)")
    top = ", ".join(f"{k} {v / s.n:.0%}" for k, v in list(res.labels.items())[:4])
    typer.echo(f"selected MLRF mode at A: {top}")
    if out_path is not None:
        typer.echo(f"wrote {out_path}")


def _write_parquet(res, path: Path, study) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    import jaxvib

    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pylist(res.rows())
    meta = {
        **res.metadata(),
        "jaxvib_version": getattr(jaxvib, "__version__", "unknown"),
        "model": study.model,
        "formulation": study.formulation,
        "rule": study.rule,
        "study_source": study.source,
    }
    table = table.replace_schema_metadata({k: str(v) for k, v in meta.items()})
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)


def _print_local(res, top: int | None) -> None:
    typer.echo(
        f"MLRF {res.mlrf_hz:.4f} Hz (mode {res.mlrf_mode + 1}, {res.mlrf_label}); "
        f"formulation {res.formulation}, rule {res.rule}"
    )
    fd = res.rel_step is not None
    head = (
        f"{'rank':>4}  {'parameter':<10} {'value':>11} {'unit':<7} {'dMLRF/dp':>12} {'elast.':>9}"
    )
    if fd:
        head += f"  {'central FD':>12} {'rel. err':>9}"
    typer.echo(head)
    for rank, r in enumerate(res.top(top), start=1):
        line = (
            f"{rank:>4}  {r.name:<10} {r.value:11.5g} {r.unit:<7} {r.gradient:12.5g} "
            f"{r.elasticity:9.5f}"
        )
        if fd:
            flag = " mode switch" if r.fd_mode_switched else ""
            # below |e| ~ 1e-8 the FD difference is rounding noise: show it as an elasticity
            err = (
                f"{r.fd_rel_error:9.2e}"
                if abs(r.elasticity) > NEGLIGIBLE_ELASTICITY
                else f"|de|={abs(r.fd_elasticity - r.elasticity):.0e}"
            )
            line += f"  {r.fd_gradient:12.5g} {err:>9}{flag}"
        typer.echo(line)
    if fd:
        typer.echo(
            f"central differences with h = {res.rel_step:g} |p|; where |elasticity| < "
            f"{NEGLIGIBLE_ELASTICITY:g} the check compares elasticities (|de|) instead"
        )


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
        out: Path = typer.Option(
            None,
            "--out",
            "-o",
            help="Directory for sobol.parquet (default: <study output_dir>/sensitivity).",
        ),
        json_: bool = JSON_OPTION,
    ) -> None:
        """Sobol first-order (Saltelli 2010) and total (Jansen) indices of the MLRF with
        bootstrap CIs, DGSM upper bounds on the total indices and linearised variance shares,
        for every varied parameter of a study, from one Saltelli A, B, AB_i design.

        Example: jaxvib sensitivity --n 4096 --target-halfwidth 0.02 --max-n 32768
        """
        from jaxvib.analysis.sobol import study_sensitivity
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
        typer.echo(
            f"study {study.source}: Sobol/DGSM of the MLRF over {', '.join(study.varied_names)}"
            f", N = {n} (x {len(study.varied) + 2} evaluations)",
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
        )
        path = out_dir / "sobol.parquet"
        _write_parquet(res, path, study)
        if json_:
            echo_json(_json_report(res, path))
            return
        _print_report(res, path)

    @app.command()
    @cli_errors
    def gradient(
        formulation: str = typer.Option(
            "paper", "--formulation", "-f", help="paper (eq. 1 literally) or absolute."
        ),
        rule: str = typer.Option(DEFAULT_RULE, "--rule", "-r", help=RULE_HELP),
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
        """dMLRF/dp (autodiff, exact eigenvalue derivative) and elasticities d ln f / d ln p of
        every parameter at one design, ranked by |elasticity|.

        Example: jaxvib gradient --set K_t=3e5 --top 10 --fd --tornado tornado.png
        """
        from jaxvib.analysis.local import local_sensitivity, tornado_chart
        from jaxvib.models import get_model

        mdl = get_model(model)
        mdl.check_formulation(formulation)
        if top < 0:
            raise UsageError(f"--top must be >= 0; got {top}")
        pset = load_parameters(model, params, set_)
        res = local_sensitivity(mdl, pset, formulation=formulation, rule=rule, fd=fd)
        if tornado is not None:
            tornado_chart(res, tornado, top=top or len(res.rows))
        if json_:
            obj = res.to_dict(top or None)
            obj["model"] = mdl.name
            obj["tornado"] = str(tornado) if tornado is not None else None
            echo_json(obj)
            return
        _print_local(res, top or None)
        if tornado is not None:
            typer.echo(f"wrote {tornado}")
