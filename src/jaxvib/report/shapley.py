"""Shapley-effect report of a study (``jaxvib shapley``): text, JSON, and the bar chart of one
index per input with its interval."""

from __future__ import annotations

from pathlib import Path


def shapley_json(res, files: dict) -> dict:
    """The JSON object ``jaxvib shapley --json`` prints."""
    r = res.result
    return {
        "parameters": {
            row["parameter"]: {
                "distribution": row["distribution"],
                "shapley": {"value": row["shapley"], "ci": [row["lo"], row["hi"]]},
                "se": row["se"],
                "shapley_hz2": row["shapley_unnormalised"],
            }
            for row in res.to_frame().to_dict("records")
        },
        **{k: v for k, v in res.metadata().items() if k not in ("variance_hz2", "confidence")},
        "confidence": r.confidence,
        "mlrf_variance_hz2": r.variance,
        "mlrf_variance_se_hz2": r.variance_se,
        "max_halfwidth": r.max_halfwidth,
        "convergence": [{"permutations": m, "max_halfwidth": h} for m, h in res.steps],
        "notes": res.notes(),
        "files": files,
    }


def shapley_lines(res) -> list[str]:
    """The text table ``jaxvib shapley`` prints."""
    r = res.result
    pct = round(100 * r.confidence)
    dep = "Gaussian copula (correlated)" if res.correlated else "independent"
    lines = [
        f"MLRF = rule {res.rule_name} ({res.rule_text}); inputs {dep}",
        f"Shapley effects from {r.n_permutations} random permutations (N_o {r.n_outer}, "
        f"N_i {r.n_inner}) and {r.n_var} variance draws: {r.n_evaluations} evaluations, "
        f"seed {res.seed}; MLRF variance {r.variance:.4g} Hz^2 (s.e. {r.variance_se:.2g})",
        f"{'parameter':<10} {'Shapley':>8} {f'[{pct}% CI]':>19}",
    ]
    for row in res.to_frame().to_dict("records"):
        lines.append(
            f"{row['parameter']:<10} {row['shapley']:8.4f} [{row['lo']:8.4f},{row['hi']:8.4f}]"
        )
    mixed = "kept" if res.keep_mixed else "dropped (--drop-mixed)"
    lines.append(
        f"sum = {float(r.effects.sum()):.4f} (1 by construction); {res.n_failed} evaluations "
        f"not usable ({r.n_permutations_dropped} permutations and {r.n_var_dropped} variance "
        f"draws dropped); {res.n_mixed} evaluations with status mixed: {mixed}"
    )
    if res.target_halfwidth is not None:
        reached = "reached" if res.converged else "NOT reached"
        steps = ", ".join(f"{m}: {h:.4f}" for m, h in res.steps)
        lines.append(
            f"target half-width {res.target_halfwidth:g}: {reached} (max half-width by "
            f"permutations: {steps})"
        )
    lines += [f"note: {n}" for n in res.notes()]
    return lines


def indices_png(names, values, ci, path: Path, *, title: str, label: str) -> Path:
    """Bar chart of one index per input with its interval (Shapley effects, given-data
    indices)."""
    import numpy as np

    from jaxvib.report.figure import ci_errors, per_input_axis, pyplot, save_figure

    plt = pyplot()
    values = np.asarray(values, dtype=float)
    ci = np.asarray(ci, dtype=float)
    fig, ax = plt.subplots(figsize=(6.0, 3.6), dpi=120)
    k = np.arange(len(names))
    ax.bar(k, values, color="#0077bb", alpha=0.8)
    ax.errorbar(k, values, yerr=ci_errors(values, ci), fmt="none", color="k", capsize=3, lw=1)
    ax.set_ylabel(label)
    per_input_axis(ax, names, title)
    fig.tight_layout()
    return save_figure(fig, path)


def write_shapley_outputs(res, out_dir: Path, study) -> dict[str, str]:
    """``shapley.parquet``, ``shapley.png`` and the folder's ``record.json`` in ``out_dir``."""
    from jaxvib.report.record import Column, Figure, Table, ranked_headline, write_record
    from jaxvib.report.table_file import write_rows

    out_dir = Path(out_dir)
    r = res.result
    pct = round(100 * r.confidence)
    rows = res.to_frame().to_dict("records")
    files = {
        "table": str(write_rows(rows, out_dir / "shapley.parquet", res.metadata())),
        "png": str(indices_png(r.names, r.effects, r.ci, out_dir / "shapley.png",
                               title=f"Shapley effects of the MLRF, {pct}% CI",
                               label="Shapley effect")),
    }  # fmt: skip
    columns = (
        Column("parameter"),
        Column("distribution"),
        Column("shapley", "1", ("lo", "hi")),
        Column("shapley_unnormalised", "Hz^2"),
    )
    mixed = "kept" if res.keep_mixed else "dropped"
    headline = ranked_headline(
        r.names, r.effects, r.ci, statistic="Shapley effect",
        subject="has the largest share of the MLRF's variance", confidence=r.confidence,
        rows=f"{r.n_permutations} permutations, {r.n_evaluations} evaluations, mixed {mixed}",
    )  # fmt: skip
    write_record(
        out_dir, "shapley", headline, study=study,
        tables=[Table("shapley.parquet", f"Shapley effects ({pct} % CI, delta method) per "
                      "input; they sum to 1", columns)],
        figures=[Figure("shapley.png", f"Shapley effects of the MLRF with {pct} % CIs")],
    )  # fmt: skip
    return files
