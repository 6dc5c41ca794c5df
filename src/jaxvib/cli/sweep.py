"""``jaxvib sweep`` (one-at-a-time sweep of one input) and ``jaxvib table3`` (the paper's
Table III and Fig. 4 re-run for every formulation and MLRF rule, with a report)."""

from __future__ import annotations

from pathlib import Path

import typer

from jaxvib.cli.common import (
    JSON_OPTION,
    MODEL_OPTION,
    PARAMS_OPTION,
    SET_OPTION,
    UsageError,
    cli_errors,
    echo_json,
    load_parameters,
)
from jaxvib.cli.modes import FORMULATION_HELP, RULE_HELP
from jaxvib.mlrf import DEFAULT_RULE

# the rules table3 compares (README "Which mode is the MLRF"; experiments/table3/REPORT.md)
TABLE3_RULES = (
    "lowest",
    DEFAULT_RULE,
    f"mac:{DEFAULT_RULE}",
    "mode:18",
    "share:ph_Tg>=0.3",
    "share:Tg>=0.3",
    "share:ph_Tg,ph_dv,ph_fp,ph_rp>=0.5",
)
RULE_NOTES = {
    "lowest": "lowest mode overall",
    DEFAULT_RULE: "lowest mode with >= 50% kinetic energy in the middle/back tyres (default)",
    f"mac:{DEFAULT_RULE}": "the default's baseline mode, tracked by MAC",
    "mode:18": "fixed 18th mode (the default's mode at the appendix design)",
    "share:ph_Tg>=0.3": "lowest mode with >= 30% kinetic energy in Tg pitch",
    "share:Tg>=0.3": "lowest mode with >= 30% kinetic energy in Tg (truck + gun)",
    "share:ph_Tg,ph_dv,ph_fp,ph_rp>=0.5": "'longitudinal': lowest pitch-dominated mode",
}
DEFAULT_OUT = Path("experiments/table3")


def _write_table(frame, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".parquet":
        frame.to_parquet(out, index=False)
    elif out.suffix == ".csv":
        frame.to_csv(out, index=False)
    else:
        raise UsageError(f"--out {out}: use a .csv or .parquet file name")


def _md_table(frame, floatfmt: str = ".4g") -> str:
    """A pandas frame as a GitHub markdown table (no extra dependency)."""
    cols = list(frame.columns)
    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        cells = [format(v, floatfmt) if isinstance(v, float) else str(v) for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _figure(path: Path, sweeps, results, rules) -> None:
    """Fig. 4 style: one panel per sweep, the paper's points and jaxvib's curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), dpi=72)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    styles = {"paper": "-", "absolute": "--"}
    for ax, sweep in zip(axes.flat, sweeps.values(), strict=False):
        part = results[results["sweep"] == sweep.name]
        for (rule, formulation, reading), g in part.groupby(
            ["rule", "formulation", "reading"], sort=False
        ):
            colour = colours[list(rules).index(rule) % len(colours)]
            ax.plot(
                g["value"],
                g["jaxvib_hz"],
                styles.get(formulation, ":"),
                color=colour,
                lw=1.2 if reading == sweep.default_reading else 0.6,
                alpha=1.0 if reading == sweep.default_reading else 0.5,
            )
        ax.plot(sweep.values, sweep.paper_hz, "ko", ms=5, label="paper Table III")
        ax.set_title(f"{sweep.name}: {sweep.label}", fontsize=9)
        ax.set_xlabel(sweep.unit)
        ax.set_ylim(0.0, 16.0)
        ax.set_ylabel("MLRF (Hz)")
        ax.grid(alpha=0.3)
    handles = [
        plt.Line2D([], [], color=colours[i % len(colours)], label=r) for i, r in enumerate(rules)
    ]
    handles += [plt.Line2D([], [], color="k", ls=s, label=f) for f, s in styles.items()]
    handles += [plt.Line2D([], [], color="k", marker="o", ls="", label="paper Table III")]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle(
        "Table III / Fig. 4 re-run (thick: reading as labelled; thin: baseline reading; "
        "y clipped at 16 Hz)",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.1, 1, 0.96))
    fig.savefig(path)
    plt.close(fig)


def write_outputs(out: Path, sweeps, results, *, rules, notes, figure: bool = True) -> list:
    """results.csv, tables/<sweep>.csv, metrics.csv, fig4.png and REPORT.md under ``out``.

    REPORT.md is generated: the numbers come from ``results``; the discussion is the committed
    ``analysis.md`` next to it (included verbatim when present).
    """
    from jaxvib.analysis.table3 import eigenvalue_bounds, table3_metrics

    out = Path(out)
    (out / "tables").mkdir(parents=True, exist_ok=True)
    written = []
    results.to_csv(out / "results.csv", index=False, float_format="%.6g")
    written.append(out / "results.csv")
    for name in sweeps:
        path = out / "tables" / f"{name}.csv"
        results[results["sweep"] == name].to_csv(path, index=False, float_format="%.6g")
        written.append(path)
    metrics = table3_metrics(results)
    metrics.to_csv(out / "metrics.csv", index=False, float_format="%.6g")
    written.append(out / "metrics.csv")
    if figure:
        _figure(out / "fig4.png", sweeps, results, rules)
        written.append(out / "fig4.png")
    lines = [
        "# Table III and Fig. 4 of the paper, re-run with jaxvib",
        "",
        "Generated by `jaxvib table3` (equivalently `python experiments/table3/run.py`); do not "
        "edit by hand: the discussion lives in `analysis.md`, the numbers in `results.csv` and "
        "`metrics.csv`.",
        "",
        "## Rules compared",
        "",
    ]
    lines += [f"- `{r}`: {notes.get(r, '')}" for r in rules]
    lines += [
        "",
        "## Best mean relative error per sweep",
        "",
        "Best over every rule, formulation and reading; `nearest` is the mean relative error of "
        "the model frequency closest to each paper point (any mode, a different mode per point "
        "allowed): no selection rule can do better than that.",
        "",
    ]
    best = metrics.loc[metrics.groupby("sweep", sort=False)["mean_rel_err"].idxmin()]
    nearest = metrics.groupby(["sweep", "reading", "formulation"], sort=False)[
        "nearest_mean_rel_err"
    ].first()
    best = best.assign(
        nearest=[nearest[(s, r, f)] for s, r, f in best[["sweep", "reading", "formulation"]].values]
    )
    lines.append(
        _md_table(
            best[
                [
                    "sweep",
                    "reading",
                    "input",
                    "rule",
                    "formulation",
                    "mean_rel_err",
                    "max_rel_err",
                    "pearson",
                    "nearest",
                ]
            ],
            ".3f",
        )
    )
    lines += ["", "## Mean relative error and trend correlation, every combination", ""]
    lines.append(
        _md_table(
            metrics[
                [
                    "sweep",
                    "reading",
                    "rule",
                    "formulation",
                    "mean_rel_err",
                    "max_rel_err",
                    "pearson",
                    "pearson_note",
                ]
            ],
            ".3f",
        )
    )
    lines += [
        "",
        "## Can any eigenfrequency of eq. (7) produce the paper's stiffness and mass rows?",
        "",
        "Model-independent bounds (min-max / Hellmann-Feynman; see "
        "`jaxvib.analysis.table3.eigenvalue_bounds`): raising one spring from k1 to k2 keeps "
        "every ordered or tracked frequency within [f1, f1 sqrt(k2/k1)]; raising one mass from "
        "m1 to m2 keeps it within [f1 sqrt(m1/m2), f1]. Pairs of consecutive Table III rows "
        "that break them (`allowed` False) cannot come from one mode of any model of the form "
        "of eq. (1), (2), (7), whatever the other parameter values; only a jump to another "
        "mode can.",
        "",
    ]
    for sweep in sweeps.values():
        bounds = eigenvalue_bounds(sweep)
        if bounds is None:
            continue
        bad = int((~bounds["allowed"]).sum())
        lines += [f"### {sweep.name}: {bad} of {len(bounds)} steps break the bounds", ""]
        lines += [_md_table(bounds, ".4g"), ""]
    lines += ["", "## Per sweep: paper vs jaxvib at the best combination", ""]
    for row in best.itertuples(index=False):
        part = results[
            (results["sweep"] == row.sweep)
            & (results["rule"] == row.rule)
            & (results["formulation"] == row.formulation)
            & (results["reading"] == row.reading)
        ]
        sweep = sweeps[row.sweep]
        lines += [
            f"### {row.sweep} ({sweep.label}; reading {row.reading} = {row.input}; "
            f"rule `{row.rule}`, {row.formulation})",
            "",
            _md_table(
                part[
                    [
                        "value",
                        "value_si",
                        "paper_hz",
                        "jaxvib_hz",
                        "abs_err_hz",
                        "rel_err",
                        "mlrf_mode",
                        "mlrf_label",
                        "nearest_hz",
                    ]
                ],
                ".4g",
            ),
            "",
        ]
    analysis = out / "analysis.md"
    if analysis.exists():
        lines += ["", analysis.read_text().rstrip(), ""]
    (out / "REPORT.md").write_text("\n".join(lines) + "\n")
    written.append(out / "REPORT.md")
    return written


def register(app: typer.Typer) -> None:
    @app.command()
    @cli_errors
    def sweep(
        param: str = typer.Option(
            ..., "--param", help="Model parameter, or a Table III input: K_S, zeta_fp, zeta_rp."
        ),
        values: str = typer.Option(None, "--values", help="Comma list of values (SI units)."),
        range_: str = typer.Option(None, "--range", help="LOW:HIGH:N, N points (SI units)."),
        log: bool = typer.Option(False, "--log", help="Geometric spacing for --range."),
        formulation: str = typer.Option("paper", "--formulation", "-f", help=FORMULATION_HELP),
        rule: str = typer.Option(DEFAULT_RULE, "--rule", "-r", help=RULE_HELP),
        params: Path = PARAMS_OPTION,
        set_: list[str] = SET_OPTION,
        k: int = typer.Option(6, "--k", help="How many lowest frequencies to report."),
        out: Path = typer.Option(None, "--out", "-o", help="Store rows in FILE (.csv/.parquet)."),
        model: str = MODEL_OPTION,
        json_: bool = JSON_OPTION,
    ) -> None:
        """MLRF (Hz, mode, label) and the k lowest frequencies along a one-at-a-time sweep.

        K_S ties K_SM and K_SB; zeta_fp / zeta_rp move a depot with both its mounts.

        Example: jaxvib sweep --param K_S --range 5e3:5e5:8 --formulation paper
        """
        from jaxvib.analysis.oat import run_sweep, sweep_values
        from jaxvib.models import get_model

        mdl = get_model(model)
        mdl.check_formulation(formulation)
        if not 1 <= k <= mdl.n_dof:
            raise UsageError(f"--k must be in 1..{mdl.n_dof}; got {k}")
        points = sweep_values(values, range_, log=log)
        base = load_parameters(model, params, set_).values
        result = run_sweep(
            mdl, base, param, points, formulation=formulation, rule=rule, n_frequencies=k
        )
        frame = result.to_frame()
        if out is not None:
            _write_table(frame, out)
        if json_:
            echo_json(
                {
                    "input": result.name,
                    "targets": dict(result.targets),
                    "formulation": result.formulation,
                    "rule": result.rule,
                    "rows": result.rows(),
                }
            )
            return
        targets = ", ".join(f"{t}{o:+g}" if o else t for t, o in result.targets.items())
        typer.echo(
            f"sweep of {param} (sets {targets}); formulation '{formulation}', rule {result.rule}"
        )
        head = " ".join(f"{'f' + str(j + 1):>8}" for j in range(k))
        typer.echo(f"{'value':>12}  {'MLRF Hz':>9} {'mode':>4}  {'label':<40} {head}")
        for row in result.rows():
            freqs = " ".join(f"{row[f'f{j + 1}_hz']:8.3f}" for j in range(k))
            typer.echo(
                f"{row['value']:12.6g}  {row['mlrf_hz']:9.4f} {row['mlrf_mode']:>4}  "
                f"{row['mlrf_label'][:40]:<40} {freqs}"
            )
        if out is not None:
            typer.echo(f"wrote {out}")

    @app.command()
    @cli_errors
    def table3(
        out: Path = typer.Option(DEFAULT_OUT, "--out", "-o", help="Output directory."),
        data: Path = typer.Option(
            None,
            "--data",
            help="A Table III description (TOML, with the CSV of the same name beside it); "
            "default: the copy shipped with the model.",
        ),
        formulation: str = typer.Option("both", "--formulation", "-f", help=FORMULATION_HELP),
        rule: list[str] = typer.Option(
            [], "--rule", "-r", help="Rules to compare (repeatable; default: the built-in list)."
        ),
        no_figure: bool = typer.Option(False, "--no-figure", help="Skip the PNG."),
        model: str = MODEL_OPTION,
    ) -> None:
        """Re-run the paper's Table III (six sweeps) for each formulation and MLRF rule; write
        results.csv, per-sweep tables, metrics.csv, fig4.png and REPORT.md under --out."""
        from jaxvib.analysis.table3 import load_table3, run_table3
        from jaxvib.models import get_model

        mdl = get_model(model)
        names = mdl.formulations if formulation == "both" else (formulation,)
        for name in names:
            mdl.check_formulation(name)
        rules = tuple(rule) or TABLE3_RULES
        sweeps = load_table3(data if data is not None else mdl.reference_data_path("table3"))
        base = mdl.reference_parameters().values
        typer.echo(
            f"Table III: {len(sweeps)} sweeps x {len(names)} formulation(s) x {len(rules)} rules"
        )
        results = run_table3(mdl, base, sweeps, formulations=names, rules=rules)
        written = write_outputs(
            out, sweeps, results, rules=rules, notes=RULE_NOTES, figure=not no_figure
        )
        for path in written:
            typer.echo(f"wrote {path}")
