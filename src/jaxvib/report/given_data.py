"""Given-data indices of a run (``jaxvib analyse``): the text table, JSON, the table file and
the bar chart of S1, delta and R2-HSIC per input."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxvib.report.figure import ci_errors, per_input_axis, pyplot, save_figure
from jaxvib.report.table_file import write_rows


def _json_of(r) -> dict:
    return {
        "n": r.n,
        "parameters": {
            row["parameter"]: {
                "S1": {"value": row["S1"], "ci": [row["S1_lo"], row["S1_hi"]]},
                "delta": {"value": row["delta"], "ci": [row["delta_lo"], row["delta_hi"]]},
                "hsic": row["hsic"],
                "r2_hsic": row["r2_hsic"],
                "r2_hsic_interval_over_subsets": [row["r2_hsic_lo"], row["r2_hsic_hi"]],
                "hsic_pvalue": row["hsic_pvalue"],  # the subsets' median
                "hsic_verdict": row["hsic_verdict"],
            }
            for row in r.to_frame().to_dict("records")
        },
        "mlrf_variance_hz2": r.variance,
    }


def _conditional(c) -> dict | None:
    return None if c is None else c.to_dict()


def _conditional_lines(c) -> list[str]:
    """A subset's label and input mean shifts (nothing where every row is used)."""
    return [] if c is None else [f"indices {c.label}", c.shift_line()]


def given_data_json(res) -> dict:
    """The ``given_data`` object of ``jaxvib analyse --json``."""
    k = res.kept
    return {
        "rows_ok_and_mixed": _json_of(k),
        "rows_ok_only": _json_of(res.dropped) if res.dropped is not None else None,
        "n_rows": res.n_rows,
        "n_mixed": res.n_mixed,
        "conditional_ok_and_mixed": _conditional(res.conditional_kept),
        "conditional_ok_only": _conditional(res.conditional_dropped),
        "excluded": res.excluded,
        "correlated": res.correlated,
        "design": res.design,
        "n_classes": k.n_classes,
        "n_hsic_rows": k.n_hsic_rows,
        "n_hsic_subsets": k.hsic_subsets,
        "hsic_verdict_rule": VERDICT_RULE,
        "n_boot": k.n_boot,
        "confidence": k.confidence,
        "estimators": res.metadata()["estimators"],
    }


VERDICT_RULE = (
    "HSIC verdict over the subsets: dependent where every subset's permutation test rejects "
    "independence at 5 %, not shown where none does, unstable k/B where they disagree (more "
    "rows per subset decide it); p is the subsets' median"
)


def _table(r, pct: int) -> list[str]:
    lines = [
        f"{'input':<10} {'S1':>7} {f'[{pct}% CI]':>17}  {'delta':>6} {f'[{pct}% CI]':>15}  "
        f"{'R2-HSIC':>7} {'[over subsets]':>17} {'p':>7}  verdict"
    ]
    floor = 1.0 / (r.hsic_permutations + 1)
    for row in r.to_frame().to_dict("records"):
        p = row["hsic_pvalue"]
        # no permutation reached the data's HSIC: the p-value is at most the resolution
        shown = f"<={p:.3f}" if p <= floor else f"{p:.3f}"
        lines.append(
            f"{row['parameter']:<10} {row['S1']:7.4f} [{row['S1_lo']:7.4f},{row['S1_hi']:7.4f}]  "
            f"{row['delta']:6.4f} [{row['delta_lo']:6.4f},{row['delta_hi']:6.4f}]  "
            f"{row['r2_hsic']:7.4f} [{row['r2_hsic_lo']:7.4f},{row['r2_hsic_hi']:7.4f}] "
            f"{shown:>7}  {row['hsic_verdict']}"
        )
    return lines


def given_data_lines(res) -> list[str]:
    """The text ``jaxvib analyse`` prints for the given-data indices."""
    k = res.kept
    pct = round(100 * k.confidence)
    excl = ", ".join(f"{r} {v}" for r, v in res.excluded.items())
    lines = [
        f"given-data indices of the MLRF from {k.n} of {res.n_rows} rows ({res.design} design; "
        f"excluded: {excl}); {k.n_classes} rank classes per input, {k.n_boot} bootstraps, "
        f"HSIC on {k.hsic_subsets} subsets of {k.n_hsic_rows} rows",
        f"rows ok and mixed ({res.n_mixed} mixed, the default):",
        *_conditional_lines(res.conditional_kept),
        *_table(k, pct),
    ]
    quiet = [
        name
        for i, name in enumerate(k.names)
        if k.s1_ci[i, 0] <= 0.0 <= k.s1_ci[i, 1] and k.hsic_verdicts()[i] == "not shown"
    ]
    if quiet:
        lines.append(
            f"{', '.join(quiet)}: S1 interval reaches 0 and HSIC does not reject independence, "
            "so their delta cannot be told from the noise of the class densities (which biases "
            "delta up, the more the fewer rows per class)"
        )
    lines.append(VERDICT_RULE)
    if res.dropped is not None:
        lines += [
            f"rows ok only ({res.n_mixed} mixed rows dropped):",
            *_conditional_lines(res.conditional_dropped),
            *_table(res.dropped, pct),
        ]
    else:
        lines.append("no mixed rows: the ok-only indices are the same")
    if res.correlated:
        lines.append(
            "inputs correlated (Gaussian copula): S1_i = Var E[MLRF | x_i] / Var MLRF includes "
            "what x_i carries of its correlated partners, so the S1 may sum to more than 1"
        )
    return lines


def write_given_data(res, path: Path) -> Path:
    """The per-input table (both row sets) as Parquet or CSV."""
    return write_rows(res.to_frame().to_dict("records"), path, res.metadata())


def given_data_png(res, path: Path) -> Path:
    """S1 and delta (with intervals) and R2-HSIC per input, mixed rows kept."""
    r = res.kept
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 3.8), dpi=120)
    k = np.arange(len(r.names))
    width = 0.27
    for off, value, ci, label, color in (
        (-width, r.s1, r.s1_ci, "S1 (partition)", "#0077bb"),
        (0.0, r.delta, r.delta_ci, "Borgonovo delta", "#ee7733"),
        (width, r.r2_hsic, None, "R2-HSIC", "#009988"),
    ):
        ax.bar(k + off, value, width, color=color, alpha=0.85, label=label)
        if ci is not None:
            err = ci_errors(value, ci)
            ax.errorbar(k + off, value, yerr=err, fmt="none", color="k", capsize=2, lw=0.8)
    ax.set_ylabel("index")
    title = f"given-data indices of the MLRF ({r.n} rows, {round(100 * r.confidence)}% CI)"
    per_input_axis(ax, r.names, title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def write_analyse_record(out_dir: Path, study, active=None, given=None, *,
                         fmt: str = "parquet") -> Path:  # fmt: skip
    """``record.json`` of ``jaxvib analyse``: the given-data table shown (else the active
    subspace's), the other named; the headline from the given-data S1 and the DGSM."""
    from jaxvib.report.record import Column, Figure, Table, ranked_headline, write_record

    tables, figures, lines = [], [], []
    if given is not None:
        k = given.kept
        pct = round(100 * k.confidence)
        tables.append(Table(f"given_data.{fmt}", f"given-data indices per input ({pct} % "
                            "bootstrap CI); 'rows' says which rows each line uses", (
            Column("parameter"), Column("rows"), Column("n"), Column("S1", "1", ("S1_lo", "S1_hi")),
            Column("delta", "1", ("delta_lo", "delta_hi")), Column("r2_hsic", "1"),
            Column("hsic_pvalue", "1"))))  # fmt: skip
        figures.append(Figure("given_data.png", f"Given-data S1, Borgonovo delta ({pct} % CI) "
                              "and R2-HSIC per input, mixed rows kept"))  # fmt: skip
        lines.append(ranked_headline(
            k.names, k.s1, k.s1_ci, statistic="given-data S1",
            subject="explains most of the MLRF's variance", confidence=k.confidence,
            rows=f"{k.n} rows of the run, ok and mixed"))  # fmt: skip
    if active is not None:
        d, a = active.dgsm, active.active
        tables.append(Table(f"active.{fmt}", "active direction w1 (bootstrap CI), DGSM bound "
                            "and linear share per input, from the run's gradients", (
            Column("input"), Column("w1", "1", ("w1_lo", "w1_hi")), Column("dgsm_bound", "1"),
            Column("linear_share", "1"))))  # fmt: skip
        tables.append(
            Table(
                f"active_eigen.{fmt}",
                "active-subspace eigenvalues",
                (Column("k"), Column("eigenvalue", "Hz^2", ("lo", "hi")), Column("share", "1")),
            )
        )
        figures.append(Figure("active.png", "Sufficient summary (MLRF against w1^T x) and the "
                              "eigenvalues with their CIs"))  # fmt: skip
        top = int(np.nanargmax(d.linear_share)) if len(d.names) else 0
        lines.append(
            f"from {active.n_used} rows with gradients: {a.names[top]} carries the "
            f"largest linear share of Var(MLRF), {d.linear_share[top]:.3g}"
        )
    return write_record(out_dir, "analyse", "; ".join(lines), study=study, tables=tables,
                        figures=figures)  # fmt: skip
