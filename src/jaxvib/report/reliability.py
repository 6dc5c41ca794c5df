"""Reliability report: the MC / FORM / IS comparison table, importance factors, JSON, the
Parquet/CSV table and the exceedance-probability figure."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from jaxvib.report.figure import save_figure

SYMBOL = {"below": "<", "above": ">"}


def method_rows(res) -> list[dict]:
    """One flat row per (threshold, method): the table written to Parquet/CSV."""
    rows = []
    for k, r in enumerate(res.rows):
        base = {
            "threshold_id": k,
            "threshold_hz": r.threshold,
            "direction": r.direction,
            "target_p": r.target if r.target is not None else math.nan,
            "chosen_by": r.chosen_by,
        }
        if r.mc is not None:
            rows.append(
                {
                    **base,
                    "method": "MC",
                    "p": r.mc.p,
                    "ci_lo": r.mc.ci[0],
                    "ci_hi": r.mc.ci[1],
                    "beta": math.nan,
                    "solver_calls": r.mc.solver_calls,
                    "n_failed": r.mc.n_failed,
                    "converged": True,
                }
            )
        f = r.form
        rows.append(
            {
                **base,
                "method": "FORM",
                "p": f.p,
                "ci_lo": math.nan,
                "ci_hi": math.nan,
                "beta": f.beta,
                "solver_calls": f.solver_calls,
                "n_failed": 0,
                "converged": f.converged,
            }
        )
        if r.importance is not None:
            s = r.importance
            rows.append(
                {
                    **base,
                    "method": "IS",
                    "p": s.p,
                    "ci_lo": s.ci[0],
                    "ci_hi": s.ci[1],
                    "beta": math.nan,
                    "solver_calls": s.solver_calls,
                    "n_failed": s.n_failed,
                    "converged": True,
                }
            )
    return rows


def importance_rows(res) -> list[dict]:
    """One row per (threshold, input): alpha_i, alpha_i^2, u*_i and the design point x*_i."""
    out = []
    for k, r in enumerate(res.rows):
        for j, name in enumerate(res.names):
            out.append(
                {
                    "threshold_id": k,
                    "threshold_hz": r.threshold,
                    "input": name,
                    "alpha": float(r.form.alpha[j]),
                    "importance": float(r.form.importance[j]),
                    "u_star": float(r.form.u_star[j]),
                    "x_star": r.x_star[name],
                }
            )
    return out


def _fmt_p(p: float) -> str:
    return f"{p:.3e}" if math.isfinite(p) else "n/a"


def reliability_lines(res) -> list[str]:
    """The readable table `jaxvib reliability` prints."""
    dep = "Gaussian copula (Nataf)" if res.correlated else "independent"
    lines = [
        f"{res.model}, formulation {res.formulation!r}, rule {res.rule!r}; "
        f"{len(res.names)} inputs ({', '.join(res.names)}), {dep}",
        f"{'F (Hz)':>9} {'target':>7}  {'method':<5} {'P':>10} {'95% CI':>23} {'beta':>7} "
        f"{'calls':>6}",
    ]
    for r in res.rows:
        sym = SYMBOL[r.direction]
        target = f"{r.target:.0e}" if r.target is not None else "-"
        head = f"{r.threshold:9.4f} {target:>7}"
        entries = []
        if r.mc is not None:
            ci = f"[{_fmt_p(r.mc.ci[0])}, {_fmt_p(r.mc.ci[1])}]"
            entries.append(("MC", r.mc.p, ci, "", r.mc.solver_calls))
        f = r.form
        note = "" if f.converged else " (not converged)"
        entries.append(("FORM", f.p, note, f"{f.beta:7.3f}", f.solver_calls))
        if r.importance is not None:
            s = r.importance
            entries.append(
                ("IS", s.p, f"[{_fmt_p(s.ci[0])}, {_fmt_p(s.ci[1])}]", "", s.solver_calls)
            )
        for i, (m, p, ci, beta, calls) in enumerate(entries):
            lines.append(
                f"{head if i == 0 else ' ' * len(head)}  {m:<5} {_fmt_p(p):>10} {ci:>23} "
                f"{beta:>7} {calls:>6}"
            )
        lines.append(
            f"{'':>18}P(MLRF {sym} {r.threshold:.4f} Hz); threshold from {r.chosen_by}; "
            + "importance alpha^2: "
            + ", ".join(
                f"{n} {a:.3f}"
                for n, a in sorted(
                    zip(res.names, r.form.importance, strict=True), key=lambda t: -t[1]
                )
                if a >= 0.0005
            )
        )
        failed = [
            f"{m} {n}"
            for m, n in (
                ("MC", r.mc.n_failed if r.mc else 0),
                ("IS", r.importance.n_failed if r.importance else 0),
            )
            if n
        ]
        if failed:
            lines.append(f"{'':>18}failed designs left out: {', '.join(failed)}")
    lines.append(
        f"solver calls: {res.solver_calls} in all (MC {res.n_mc} shared by every threshold"
        + (
            f", {res.selection_calls} choosing thresholds by inverse FORM"
            if res.selection_calls
            else ""
        )
        + f"); MC seed {res.seed}"
    )
    return lines


def reliability_json(res, files: dict | None = None) -> dict:
    """The JSON object `jaxvib reliability --json` prints."""
    thresholds = []
    for r in res.rows:
        f = r.form
        item = {
            "threshold_hz": r.threshold,
            "direction": r.direction,
            "target_p": r.target,
            "chosen_by": r.chosen_by,
            "form": {
                "beta": f.beta,
                "p": f.p,
                "converged": f.converged,
                "message": f.message,
                "iterations": f.iterations,
                "solver_calls": f.solver_calls,
                "u_star": f.u_star,
                "x_star": r.x_star,
                "alpha": dict(zip(res.names, f.alpha, strict=True)),
                "importance": dict(zip(res.names, f.importance, strict=True)),
            },
        }
        if r.mc is not None:
            item["mc"] = {
                "p": r.mc.p,
                "ci": list(r.mc.ci),
                "count": r.mc.count,
                "n_ok": r.mc.n_ok,
                "n_failed": r.mc.n_failed,
                "solver_calls": r.mc.solver_calls,
                "confidence": r.mc.confidence,
                "interval": "wilson",
            }
        if r.importance is not None:
            s = r.importance
            item["is"] = {
                "p": s.p,
                "se": s.se,
                "ci": list(s.ci),
                "cov": s.cov,
                "n_ok": s.n_ok,
                "n_failed": s.n_failed,
                "n_hits": s.n_hits,
                "solver_calls": s.solver_calls,
                "confidence": s.confidence,
            }
        thresholds.append(item)
    return {
        "model": res.model,
        "formulation": res.formulation,
        "rule": res.rule,
        "study": res.study_source,
        "study_hash": res.study_hash,
        "inputs": list(res.names),
        "correlated": res.correlated,
        "n_mc": res.n_mc,
        "n_is": res.n_is,
        "seed": res.seed,
        "solver_calls": res.solver_calls,
        "selection_calls": res.selection_calls,
        "thresholds": thresholds,
        "files": files or {},
    }


def write_rows(rows: list[dict], path: Path, metadata: dict | None = None) -> Path:
    """Write rows as Parquet (``.parquet``) or CSV (``.csv``), atomically."""
    import pyarrow as pa

    from jaxvib.store.atomic import write_table, write_text

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pylist(rows)
    if path.suffix == ".csv":
        import io

        import pyarrow.csv as pcsv

        buf = io.BytesIO()
        pcsv.write_csv(table, buf)
        return write_text(path, buf.getvalue().decode())
    if path.suffix != ".parquet":
        raise ValueError(f"{path}: table output must end in .parquet or .csv")
    return write_table(path, table, metadata={k: str(v) for k, v in (metadata or {}).items()})


def write_reliability(res, path: Path) -> list[Path]:
    """The method table at ``path`` and the importance factors beside it (``*_alpha``)."""
    meta = {
        "model": res.model,
        "formulation": res.formulation,
        "rule": res.rule,
        "study_hash": res.study_hash,
        "seed": res.seed,
    }
    path = Path(path)
    alpha = path.with_name(path.stem + "_alpha" + path.suffix)
    return [write_rows(method_rows(res), path, meta), write_rows(importance_rows(res), alpha, meta)]


def reliability_png(res, path: Path) -> Path:
    """P(MLRF < F) (or > F) against F: the MC curve, FORM and IS with their intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    direction = res.rows[0].direction if res.rows else "below"
    v = res.mc_values
    if v.size:
        p = np.arange(1, v.size + 1) / v.size
        x, y = (v, p) if direction == "below" else (v[::-1], p)
        ax.step(x, y, where="post", color="#999999", lw=1.0, label=f"MC ({v.size} ok)")
    for k, r in enumerate(res.rows):
        lab = k == 0
        ax.plot(r.threshold, r.form.p, "s", color="#cc3311", label="FORM" if lab else None)
        if r.importance is not None and r.importance.p > 0:
            s = r.importance
            err = [[s.p - s.ci[0]], [s.ci[1] - s.p]]
            ax.errorbar(
                r.threshold,
                s.p,
                yerr=err,
                fmt="o",
                color="#0077bb",
                capsize=3,
                label="IS (95% CI)" if lab else None,
            )
        if r.mc is not None and r.mc.p > 0:
            err = [[r.mc.p - r.mc.ci[0]], [r.mc.ci[1] - r.mc.p]]
            ax.errorbar(
                r.threshold,
                r.mc.p,
                yerr=err,
                fmt="^",
                color="#444444",
                capsize=3,
                mfc="none",
                label="MC (Wilson 95%)" if lab else None,
            )
    ax.set_yscale("log")
    ax.set_xlabel("threshold F (Hz)")
    ax.set_ylabel(f"P(MLRF {SYMBOL[direction]} F)")
    ax.set_title(f"{res.model} ({res.formulation}): MC, FORM and IS")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)
