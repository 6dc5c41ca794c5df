"""Robust-design report: table text, JSON object, Parquet/CSV files and the history figure."""

from __future__ import annotations

from pathlib import Path

from jaxvib.analysis.robust import RobustResult
from jaxvib.report.figure import save_figure

FLAT = 1e-9  # |gradient| (normalised coordinates) / |S| below this: S does not see the design
# scipy's L-BFGS-B states its ABNORMAL stop with an empty reason ("ABNORMAL: "): what it means
ABNORMAL = (
    "ABNORMAL: the line search found no step that improves the statistic, even after "
    "resetting the BFGS memory; the optimum is the last accepted point"
)


def optimiser_message(message: str) -> str:
    """The optimiser's stop ``message``, with the reason scipy leaves out where it gives none."""
    status, _, reason = message.partition(":")
    if reason.strip():
        return message
    return ABNORMAL if status.strip() == "ABNORMAL" else status.strip()


def design_rows(res: RobustResult) -> list[dict]:
    """One row per design variable: bounds, start, optimum, active bound, gradient."""
    return [
        {
            "variable": name,
            "low": res.bounds[name][0],
            "high": res.bounds[name][1],
            "start": float(res.start[name]),
            "optimum": float(res.optimum[name]),
            "active_bound": res.active_bounds.get(name, ""),
            "gradient": float(res.gradient[name]),
        }
        for name in res.design_names
    ]


def history_rows(res: RobustResult) -> list[dict]:
    return [
        {"iteration": h.iteration, "statistic": h.statistic, "grad_norm": h.grad_norm,
         **{k: float(v) for k, v in h.design.items()}}
        for h in res.history
    ]  # fmt: skip


def as_json(res: RobustResult, files: dict | None = None) -> dict:
    v = res.verification
    return {
        "statistic": res.statistic.kind,
        "description": res.statistic.describe(),
        "q": res.statistic.q,
        "k": res.statistic.k,
        "below_hz": res.statistic.below,
        "bandwidth_hz": res.bandwidth,
        "design": design_rows(res),
        "tolerances": list(res.tolerance_names),
        "saa": {
            "n": res.n_saa,
            "n_ok": res.n_ok,
            "start": res.saa_start,
            "optimum": res.saa_optimum,
        },  # fmt: skip
        "verification": None
        if v is None
        else {
            "n": v.n,
            "seed": v.seed,
            "start": v.start,
            "optimum": v.optimum,
            "improvement": v.improvement,
            "ci": list(v.ci),
            "confidence": v.confidence,
            "n_ok_start": v.n_ok_start,
            "n_ok_optimum": v.n_ok_optimum,
        },  # fmt: skip
        "converged": res.converged,
        "message": optimiser_message(res.message),
        "n_function_evals": res.n_function_evals,
        "n_solves": res.n_solves,
        "history": history_rows(res),
        "files": files or {},
    }


def table_text(res: RobustResult) -> str:
    s = res.statistic
    lines = [
        f"robust design: {s.describe()}",
        f"tolerances: {', '.join(res.tolerance_names)}; SAA with common random numbers, "
        f"n = {res.n_saa} ({res.n_ok_start} ok at the start, {res.n_ok} at the optimum)",
    ]
    if s.kind == "prob-below":
        lines.append(f"logistic smoothing width h = {res.bandwidth:.4g} Hz")
    lines.append(
        f"{'variable':<10} {'low':>10} {'high':>10} {'start':>11} {'optimum':>11} "
        f"{'bound':>6} {'dS/dx at opt':>13}"
    )
    for r in design_rows(res):
        lines.append(
            f"{r['variable']:<10} {r['low']:10.5g} {r['high']:10.5g} {r['start']:11.6g} "
            f"{r['optimum']:11.6g} {r['active_bound'] or '-':>6} {r['gradient']:13.4g}"
        )
    lines.append(
        f"SAA statistic: start {res.saa_start:.6g}, optimum {res.saa_optimum:.6g} "
        f"({len(res.history) - 1} iterations, {res.n_function_evals} evaluations, "
        f"{res.n_solves} solves; {optimiser_message(res.message)})"
    )
    v = res.verification
    if v is not None:
        pct = round(100 * v.confidence)
        lines.append(
            f"fresh MC sample (n = {v.n}, seed {v.seed}; paired over the {v.n_both} rows ok for "
            f"both): start {v.start:.6g}, "
            f"optimum {v.optimum:.6g}, improvement {v.improvement:.4g} "
            f"[{pct}% CI {v.ci[0]:.4g}, {v.ci[1]:.4g}]"
        )
        if v.ci[0] > 0:
            verdict = "significant (the CI excludes 0)"
        elif v.ci == (0.0, 0.0) and v.improvement == 0.0:
            verdict = "none (start and optimum give identical values on every fresh row)"
        else:
            verdict = "NOT significant (the CI includes 0 or lies below it)"
        lines.append(f"verified improvement: {verdict}")
    g0 = res.history[0].grad_norm
    if g0 <= FLAT * max(1.0, abs(res.saa_start)):
        lines.append(
            f"note: |dS/dz| at the start is {g0:.2g}, zero to round-off: under this rule the "
            "MLRF does not depend on these design variables"
        )
    return "\n".join(lines)


def write_outputs(res: RobustResult, out_dir: Path, study=None) -> dict[str, str]:
    """``history.parquet``, ``history.csv``, ``optimum.csv`` (with each variable's unit where
    the ``study`` is given), ``history.png`` and the folder's ``record.json`` in out_dir."""
    import pandas as pd
    import pyarrow as pa

    from jaxvib.report.record import input_units
    from jaxvib.store.atomic import write_table

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    hist = pd.DataFrame(history_rows(res))
    meta = {"jaxvib.robust.statistic": res.statistic.describe()}
    write_table(out_dir / "history.parquet", pa.Table.from_pandas(hist, preserve_index=False),
                metadata=meta)  # fmt: skip
    hist.to_csv(out_dir / "history.csv", index=False, float_format="%.10g")
    optimum = pd.DataFrame(design_rows(res))
    if study is not None:
        optimum.insert(1, "unit", optimum["variable"].map(input_units(study.model)))
    optimum.to_csv(out_dir / "optimum.csv", index=False, float_format="%.10g")
    png = out_dir / "history.png"
    history_figure(res, png)
    write_robust_record(res, out_dir, study)
    return {k: str(out_dir / k) for k in ("history.parquet", "history.csv", "optimum.csv")} | {
        "history.png": str(png)
    }


def history_figure(res: RobustResult, path: Path) -> None:
    """Statistic per iteration (left) and the normalised design variables (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = [h.iteration for h in res.history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(it, [h.statistic for h in res.history], "o-")
    a.set_xlabel("L-BFGS-B iteration")
    a.set_ylabel("SAA objective, failed rows as 0 Hz" if res.statistic.maximise else "smoothed P")
    a.set_title(res.statistic.describe(), fontsize=9)
    for name in res.design_names:
        lo, hi = res.bounds[name]
        b.plot(it, [(h.design[name] - lo) / (hi - lo) for h in res.history], "o-", label=name)
    b.set_ylim(-0.05, 1.05)
    b.set_xlabel("L-BFGS-B iteration")
    b.set_ylabel("(x - low) / (high - low)")
    b.legend(fontsize=8)
    v = res.verification
    if v is not None:
        fig.suptitle(
            f"fresh sample: improvement {v.improvement:.3g} "
            f"[{round(100 * v.confidence)}% CI {v.ci[0]:.3g}, {v.ci[1]:.3g}]",
            fontsize=9,
        )
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def write_robust_record(res: RobustResult, out_dir: Path, study) -> Path:
    """``record.json`` of a robust design: the optimum table shown, the history named."""
    from jaxvib.report.record import Column, Figure, Table, write_record

    s = res.statistic
    unit = "1" if s.kind == "prob-below" else "Hz"
    per_unit = f"{unit} per unit of the variable"
    columns = (
        [Column("variable")]
        + ([Column("unit")] if study is not None else [])
        + [
            Column("low", "SI"),
            Column("high", "SI"),
            Column("start", "SI"),
            Column("optimum", "SI"),
            Column("active_bound"),
            Column("gradient", per_unit),
        ]
    )
    moved = ", ".join(
        f"{n} {res.start[n]:.4g} -> {res.optimum[n]:.4g}"
        + (f" (at its {res.active_bounds[n]} bound)" if n in res.active_bounds else "")
        for n in res.design_names
    )
    headline = f"{s.describe()}: {moved}; SAA {res.saa_start:.4g} -> {res.saa_optimum:.4g}"
    v = res.verification
    if v is not None:
        verdict = "significant" if v.ci[0] > 0 else "not significant"
        headline += (f"; on a fresh sample of {v.n} the improvement is {v.improvement:.3g} "
                     f"[{v.ci[0]:.3g}, {v.ci[1]:.3g}] ({round(100 * v.confidence)} % CI, "
                     f"{verdict})")  # fmt: skip
    return write_record(
        out_dir, "optimise", headline, study=study,
        tables=[Table("optimum.csv", "design variables: bounds, start and optimum (the "
                      "'unit' column gives each row's unit), dS/dx at the optimum", columns),
                Table("history.parquet", "the statistic and design at each L-BFGS-B "
                      "iteration (also history.csv)", (Column("iteration"),
                                                      Column("statistic", unit)))],
        figures=[Figure("history.png", "The statistic and the normalised design variables "
                        "per iteration")],
    )  # fmt: skip
