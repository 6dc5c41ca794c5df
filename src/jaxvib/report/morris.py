"""Morris-screening report of a study (``jaxvib morris``): text, JSON and the figure (the
Morris plane and mu* against its exact-gradient limit)."""

from __future__ import annotations

from pathlib import Path

MAPPING_TEXT = {
    "grid": "grid: quantile q = u, levels at each input's bounds (the standard Morris design, "
    "as SALib's)",
    "centred-quantile": "centred-quantile: q = (u (p - 1) + 1/2) / p, the centres of p "
    "equal-probability intervals; a step moves q by Delta (p - 1) / p and never reaches a "
    "bound, so mu* and sigma are smaller than a standard Morris run's",
}


def _step_text(lo: float, hi: float) -> str:
    return f"{lo:.4g}" if abs(hi - lo) <= 1e-9 * max(abs(hi), 1e-300) else f"{lo:.3g}-{hi:.3g}"


def morris_json(res, files: dict) -> dict:
    """The JSON object ``jaxvib morris --json`` prints."""
    m, a = res.morris, res.agreement
    return {
        "parameters": {
            row["parameter"]: {
                "distribution": row["distribution"],
                "mu": row["mu"],
                "mu_star": {"value": row["mu_star"], "ci": [row["mu_star_lo"], row["mu_star_hi"]]},
                "sigma": row["sigma"],
                "step_in_input_units": [row["step_lo"], row["step_hi"]],
                "gradient_mu_star": {
                    "value": row["gradient_mu_star"],
                    "se": row["gradient_mu_star_se"],
                },
                "dgsm_nu_u": row["dgsm_nu_u"],
                "ratio": row["ratio"],
            }
            for row in res.to_frame().to_dict("records")
        },
        **{k: v for k, v in res.metadata().items() if k not in ("confidence", "delta")},
        "confidence": m.confidence,
        "delta": m.delta,
        "mapping_text": MAPPING_TEXT[res.mapping],
        "spearman_mu_star_dgsm": a.spearman_mu_star_dgsm,
        "same_top": a.same_top,
        "files": files,
    }


def morris_lines(res) -> list[str]:
    """The text table ``jaxvib morris`` prints, with the agreement to the exact gradients."""
    m, a = res.morris, res.agreement
    pct = round(100 * m.confidence)
    lines = [
        f"MLRF = rule {res.rule_name} ({res.rule_text})",
        f"Morris screening: {m.n_trajectories} trajectories ({m.n_dropped} dropped), "
        f"{m.levels} levels, step {m.delta:.4g} in u; {res.n_evaluations} evaluations, seed "
        f"{res.seed}; effects in Hz per unit of u (the design's unit coordinate)",
        f"mapping {MAPPING_TEXT[res.mapping]}; step = |x after - x before| in input units",
        f"{'parameter':<10} {'step':>17} {'mu':>9} {'mu*':>9} {f'[{pct}% CI]':>21} "
        f"{'sigma':>9}  {'E|df/du|':>9} {'mu*/grad':>8}",
    ]
    for row in res.to_frame().to_dict("records"):
        lines.append(
            f"{row['parameter']:<10} {_step_text(row['step_lo'], row['step_hi']):>17} "
            f"{row['mu']:9.4g} {row['mu_star']:9.4g} "
            f"[{row['mu_star_lo']:9.4g},{row['mu_star_hi']:9.4g}] {row['sigma']:9.4g}  "
            f"{row['gradient_mu_star']:9.4g} {row['ratio']:8.3f}"
        )
    agree = "the same" if a.same_top else "a different"
    lines.append(
        f"agreement with the exact-gradient DGSM at {a.n_points} trajectory points: Spearman "
        f"rank correlation of mu* with sqrt(nu_u) {a.spearman_mu_star_dgsm:.3f}, {agree} "
        "top input; mu*/E|df/du| far above 1 marks jumps of the MLRF (mode switches) inside a "
        "step that the gradient does not see"
    )
    mixed = "kept" if res.keep_mixed else "dropped (--drop-mixed)"
    lines.append(
        f"{res.n_failed} evaluations not usable; {res.n_mixed} with status mixed: {mixed}; "
        f"{res.n_flagged_cluster} gradient points at a repeated eigenvalue left out"
    )
    return lines


def morris_png(res, path: Path) -> Path:
    """sigma against mu* (the Morris plane) and mu* against its gradient limit E|df/du|."""
    import numpy as np

    from jaxvib.report.figure import ci_errors, per_input_axis, pyplot, save_figure

    plt = pyplot()
    m, a = res.morris, res.agreement
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10.0, 4.0), dpi=120)
    err = ci_errors(m.mu_star, m.mu_star_ci)
    ax.errorbar(m.mu_star, m.sigma, xerr=err, fmt="o", color="#0077bb", capsize=2)
    for name, xv, yv in zip(m.names, m.mu_star, m.sigma, strict=True):
        ax.annotate(name, (xv, yv), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xlabel("mu* (Hz per unit u)")
    ax.set_ylabel("sigma (Hz per unit u)")
    ax.set_title("Morris: mu* and sigma", fontsize=9)
    ax.grid(True, alpha=0.3)
    k = np.arange(len(m.names))
    bx.bar(k - 0.2, m.mu_star, 0.4, color="#0077bb", label="mu* (elementary effects)")
    bx.bar(k + 0.2, a.gradient_mu_star, 0.4, color="#cc3311", label="E|df/du| (exact gradient)")
    per_input_axis(bx, m.names, f"agreement: Spearman {a.spearman_mu_star_dgsm:.2f}")
    bx.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def write_morris_outputs(res, out_dir: Path, study) -> dict[str, str]:
    """``morris.parquet``, ``morris.png`` and the folder's ``record.json`` in ``out_dir``."""
    from jaxvib.report.record import Column, Figure, Table, ranked_headline, write_record
    from jaxvib.report.table_file import write_rows

    out_dir = Path(out_dir)
    m = res.morris
    rows = res.to_frame().to_dict("records")
    files = {
        "table": str(write_rows(rows, out_dir / "morris.parquet", res.metadata())),
        "png": str(morris_png(res, out_dir / "morris.png")),
    }
    unit = "Hz per unit u"  # an elementary effect is df/du on the unit grid
    columns = (Column("parameter"), Column("distribution"), Column("mu", unit),
               Column("mu_star", unit, ("mu_star_lo", "mu_star_hi")), Column("sigma", unit),
               Column("gradient_mu_star", unit))  # fmt: skip
    headline = ranked_headline(
        m.names, m.mu_star, m.mu_star_ci, statistic="mu*", subject="moves the MLRF most",
        confidence=m.confidence,
        rows=f"{m.n_trajectories} trajectories, {m.levels} levels; Spearman rank agreement "
        f"with the exact gradients' E|df/du| {res.agreement.spearman_mu_star_dgsm:.2f}",
    )  # fmt: skip
    write_record(
        out_dir, "morris", headline, study=study,
        tables=[Table("morris.parquet", "Morris elementary effects per input (mu* with its "
                      "bootstrap CI) and the exact gradients' E|df/du|", columns)],
        figures=[Figure("morris.png", "The Morris plane (sigma against mu*) and mu* against "
                        "the gradient's E|df/du|")],
    )  # fmt: skip
    return files
