"""Sensitivity reports: the Sobol/DGSM table of a study (with S2 and the convergence history of
a grown design), the local (one-design) table, their JSON forms, the sensitivity Parquet files
and the convergence figure."""

from __future__ import annotations

import math
from pathlib import Path

from jaxvib.analysis.local import NEGLIGIBLE_ELASTICITY
from jaxvib.report.convergence import convergence_lines, convergence_rows
from jaxvib.report.record import Column


def study_json(res, out_path: Path | None) -> dict:
    """The JSON object ``jaxvib sensitivity --json`` prints."""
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
        "rule_name": res.rule_name,
        "rule": res.rule_text,
        "n_flagged_cluster": res.n_flagged,
        "n_not_ok_a_rows": res.n_not_ok,
        "n_gradient_rows": res.dgsm.n,
        "gradient_rule_name": meta["gradient_rule_name"],
        "gradient_rule": meta["gradient_rule"],
        "low_frame_fraction": res.low_frame_fraction,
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
        "keep_mixed": res.keep_mixed,
        "n_mixed": res.n_mixed,
        "conditional": None if res.conditional is None else res.conditional.to_dict(),
        "second_order": [
            {
                "parameters": [r["parameter_i"], r["parameter_j"]],
                "S2": {"value": r["S2"], "ci": [r["S2_lo"], r["S2_hi"]]},
            }
            for r in res.sobol.s2_rows()
        ],
        "convergence": convergence_rows(res.steps),
        "parquet": str(out_path) if out_path is not None else None,
    }


def study_lines(res, out_path: Path | None) -> list[str]:
    """The text table ``jaxvib sensitivity`` prints: S1, ST with CIs, DGSM bound, linear share."""
    s = res.sobol
    pct = round(100 * s.confidence)
    meta = res.metadata()
    lines = [
        f"MLRF = rule {res.rule_name} ({res.rule_text})",
        f"MLRF over N = {s.n} base rows ({res.n_evaluations} evaluations, {res.sequence} "
        f"design, seed {res.seed}): mean {s.mean:.4f} Hz, variance {s.variance:.4f} Hz^2",
        f"{'parameter':<10} {'S1':>7} {f'[{pct}% CI]':>17}  {'ST':>7} {f'[{pct}% CI]':>17}  "
        f"{'DGSM bound':>10}  {'linear':>7}",
    ]
    for r in res.rows():
        bound = f"{r['dgsm_bound']:10.4f}" if math.isfinite(r["dgsm_bound"]) else f"{'n/a':>10}"
        lines.append(
            f"{r['parameter']:<10} {r['S1']:7.4f} [{r['S1_lo']:7.4f},{r['S1_hi']:7.4f}]  "
            f"{r['ST']:7.4f} [{r['ST_lo']:7.4f},{r['ST_hi']:7.4f}]  {bound}  "
            f"{r['linear_share']:7.4f}"
        )
    target = ""
    if res.target_halfwidth is not None:
        state = "reached" if res.converged else "NOT reached"
        target = f" (target {res.target_halfwidth}: {state})"
    lines.append(
        f"sum S1 = {float(s.s1.sum()):.4f}, sum linear = {float(res.dgsm.linear_share.sum()):.4f};"
        f" max CI half-width {s.max_halfwidth:.4f}{target}"
    )
    if s.n_dropped:
        lines.append(f"{s.n_dropped} base rows dropped (a failed design among their evaluations)")
    mixed = "kept" if res.keep_mixed else "dropped (--drop-mixed)"
    lines.append(f"{res.n_mixed} evaluations with status mixed: {mixed}")
    if res.conditional is not None:
        lines.append(
            f"indices {res.conditional.label}: not a variance decomposition over the study's "
            "inputs (the rows kept are no longer a sample of their product)"
        )
        lines.append(res.conditional.shift_line())
    lines += second_order_lines(s)
    if res.target_halfwidth is not None:
        lines += convergence_lines(res.steps, res.target_halfwidth)
    lines.append(
        f"DGSM and linear shares from {res.dgsm.n} of {s.n + s.n_dropped} A rows: "
        f"{res.n_flagged} flagged at a repeated eigenvalue (mlrf_cluster > 1), "
        f"{res.n_not_ok} not usable; rule {meta['gradient_rule_name']}: {meta['gradient_rule']}"
    )
    broken = [r["parameter"] for r in res.rows() if r["dgsm_bound"] < r["ST_lo"]]
    if broken:
        lines.append(
            f"DGSM bound below the ST interval for {', '.join(broken)}: the bound holds for an "
            "MLRF differentiable over the whole input box; this one is not (it jumps where the "
            "selected mode changes), and per-sample gradients do not see the jumps"
        )
    top = ", ".join(f"{k} {v / s.n:.0%}" for k, v in list(res.labels.items())[:4])
    lines.append(f"selected MLRF mode at A: {top}")
    if out_path is not None:
        lines.append(f"wrote {out_path}")
    return lines


def second_order_lines(s) -> list[str]:
    """S2 of every pair with its interval ([] without second order)."""
    rows = s.s2_rows()
    if not rows:
        return []
    pct = round(100 * s.confidence)
    lines = [f"second order (Saltelli 2002): {'pair':<21} {'S2':>7} {f'[{pct}% CI]':>17}"]
    for r in rows:
        pair = f"{r['parameter_i']} x {r['parameter_j']}"
        lines.append(f"{'':<30}{pair:<21} {r['S2']:7.4f} [{r['S2_lo']:7.4f},{r['S2_hi']:7.4f}]")
    return lines


def write_study_parquet(res, path: Path, study) -> Path:
    """One row per varied input (``res.rows()``) with the provenance as schema metadata."""
    import pyarrow as pa

    from jaxvib._version import __version__
    from jaxvib.store.atomic import write_table

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {
        **res.metadata(),
        "jaxvib_version": __version__,
        "model": study.model,
        "formulation": study.formulation,
        "study_source": study.source,
    }
    table = pa.Table.from_pylist(res.rows())
    return write_table(path, table, metadata={k: str(v) for k, v in meta.items()})


def cluster_lines(res, top: int | None) -> list[str]:
    """The flag and the defined derivatives at a repeated selected eigenvalue (else [])."""
    if res.gradient_defined:
        return []
    c = res.cluster
    modes = ", ".join(str(int(j) + 1) for j in c.members)
    lines = [
        f"FLAG: the selected eigenvalue is repeated: modes {modes} lie within a relative gap "
        f"of {c.gap:.1e} (cluster separation {c.separation:.1e}); the MLRF has NO gradient "
        "here. The dMLRF/dp column below is the gradient of the cluster's mean frequency; "
        "the selected branch's one-sided derivatives and the cluster's directional "
        "derivatives (branch slopes along +p) are:",
        f"{'parameter':<10} {'d+/dp':>12} {'d-/dp':>12} {'d mean/dp':>12}  branch slopes",
    ]
    for r in res.top(top):
        slopes = ", ".join(f"{v:.5g}" for v in c.directional_derivatives[r.name])
        lines.append(
            f"{r.name:<10} {c.right[r.name]:12.5g} {c.left[r.name]:12.5g} "
            f"{c.mean_gradient[r.name]:12.5g}  [{slopes}]"
        )
    return lines


def local_lines(res, top: int | None) -> list[str]:
    """The text table ``jaxvib gradient`` prints (ranked by |elasticity|, optional FD check);
    at a repeated eigenvalue a flag and the directional derivatives first."""
    lines = [
        f"MLRF {res.mlrf_hz:.4f} Hz (mode {res.mlrf_mode + 1}, {res.mlrf_label}); "
        f"formulation {res.formulation}, rule {res.rule_name or res.rule} = {res.rule}; "
        f"relative gap to the nearest mode {res.neighbour_gap:.2e}"
    ]
    lines += cluster_lines(res, top)
    fd = res.rel_step is not None
    deriv = "dMLRF/dp" if res.gradient_defined else "d mean/dp"
    head = f"{'rank':>4}  {'parameter':<10} {'value':>11} {'unit':<7} {deriv:>12} {'elast.':>9}"
    if fd:
        head += f"  {'central FD':>12} {'rel. err':>9}"
    lines.append(head)
    for rank, r in enumerate(res.top(top), start=1):
        line = (
            f"{rank:>4}  {r.name:<10} {r.value:11.5g} {r.unit:<7} {r.gradient:12.5g} "
            f"{r.elasticity:9.5f}"
        )
        if fd:
            flag = " mode switch" if r.fd_mode_switched else ""
            err = (
                f"{r.fd_rel_error:9.2e}"
                if abs(r.elasticity) > NEGLIGIBLE_ELASTICITY
                else f"|de|={abs(r.fd_elasticity - r.elasticity):.0e}"
            )
            line += f"  {r.fd_gradient:12.5g} {err:>9}{flag}"
        lines.append(line)
    if fd:
        lines.append(
            f"central differences with h = {res.rel_step:g} |p|; where |elasticity| < "
            f"{NEGLIGIBLE_ELASTICITY:g} the check compares elasticities (|de|) instead"
        )
    return lines


def write_study_outputs(res, out_dir: Path, study, *, second_order: bool = False,
                        target_halfwidth: float | None = None) -> dict[str, str]:  # fmt: skip
    """Everything ``jaxvib sensitivity`` writes into ``out_dir``: ``sobol.parquet``, its bar
    chart, S2 and the convergence history where asked, and the folder's ``record.json``;
    returns the files (key -> path) as the JSON output names them."""
    from jaxvib.report.convergence import convergence_png, write_convergence
    from jaxvib.report.record import Column, Figure, Table, ranked_headline, write_record
    from jaxvib.report.sobol_chart import sobol_png
    from jaxvib.report.table_file import write_rows

    out_dir = Path(out_dir)
    s = res.sobol
    pct = round(100 * s.confidence)
    files = {"table": str(write_study_parquet(res, out_dir / "sobol.parquet", study))}
    files["png"] = str(sobol_png(s, out_dir / "sobol.png"))
    tables = [Table("sobol.parquet", f"Sobol indices ({pct} % bootstrap CI), DGSM bound and "
                    "linear share of Var(MLRF) per input", SOBOL_COLUMNS)]  # fmt: skip
    figures = [Figure("sobol.png", f"First-order (S1) and total (ST) Sobol indices, {pct} % CI, "
                      f"N = {s.n} base rows")]  # fmt: skip
    if second_order:
        files["second_order"] = str(
            write_rows(s.s2_rows(), out_dir / "sobol_s2.parquet", res.metadata())
        )
        tables.append(
            Table(
                "sobol_s2.parquet",
                "second-order indices S2 per pair",
                (
                    Column("parameter_i"),
                    Column("parameter_j"),
                    Column("S2", "1", ("S2_lo", "S2_hi")),
                ),
            )
        )
    if target_halfwidth is not None:
        files["convergence"] = str(
            write_convergence(res.steps, out_dir / "convergence.parquet", res.metadata())
        )
        files["convergence_png"] = str(
            convergence_png(res.steps, target_halfwidth, out_dir / "convergence.png")
        )
        figures.append(Figure("convergence.png", "CI half-widths per doubling of N"))
    rows = f"N = {s.n} base rows, {res.n_evaluations} evaluations, mixed rows " + (
        "kept" if res.keep_mixed else "dropped"
    )
    headline = ranked_headline(
        s.names, s.st, s.st_ci, statistic="ST", subject="explains most of the MLRF's variance",
        confidence=s.confidence, rows=rows,
    )  # fmt: skip
    write_record(out_dir, "sensitivity", headline, study=study, tables=tables, figures=figures)
    return files


SOBOL_COLUMNS = (
    Column("parameter"),
    Column("distribution"),
    Column("S1", "1", ("S1_lo", "S1_hi")),
    Column("ST", "1", ("ST_lo", "ST_hi")),
    Column("dgsm_bound", "1"),
    Column("linear_share", "1"),
)
