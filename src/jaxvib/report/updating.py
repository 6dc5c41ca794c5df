"""Model-updating report: tables, JSON object, Parquet/CSV files and the figure."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from jaxvib.analysis.updating import SingleChange, UpdateResult
from jaxvib.report.figure import pyplot, save_figure

SAME_MODE_MAC = 0.8  # below this the matched mode no longer has the family's shape (stated)


def parameter_rows(res: UpdateResult) -> list[dict]:
    return [
        {
            "parameter": p,
            "nominal": res.nominal[p],
            "estimate": res.estimate[p],
            "ratio": res.ratio[p],
            "se_log": res.se_log[p],
            "low": res.bounds[p][0],
            "high": res.bounds[p][1],
            "active_bound": res.active_bounds.get(p, ""),
            "undetermined": p in res.undetermined,
        }
        for p in res.parameters
    ]


def target_rows(res: UpdateResult) -> list[dict]:
    return [
        {
            "target": t.name,
            "rule": t.rule,
            "target_hz": t.hz,
            "nominal_hz": float(res.nominal_hz[j]),
            "fitted_hz": float(res.fitted_hz[j]),
            "residual": float(res.residuals[j]),
            "mode": int(res.fitted_mode[j]) + 1,
            "mac": float(res.mac[j]),
            "mac_margin": float(res.mac_margin[j]),
        }
        for j, t in enumerate(res.targets)
    ]


def single_rows(changes: dict[str, list[SingleChange]]) -> list[dict]:
    return [
        {"target": name, "parameter": c.parameter, "elasticity": c.elasticity,
         "ratio": c.ratio, "change_pct": 100 * (c.ratio - 1), "reached": c.reached,
         "residual": c.residual, "at_bound": c.at_bound, "mac": c.mac}
        for name, rows in changes.items() for c in rows
    ]  # fmt: skip


def as_json(res: UpdateResult, single: dict | None = None, files: dict | None = None) -> dict:
    return {
        "parameters": parameter_rows(res),
        "targets": target_rows(res),
        "singular_values": res.singular_values.tolist(),
        "right_singular_vectors": res.right_vectors.tolist(),
        "correlation": res.correlation.tolist(),
        "undetermined": list(res.undetermined),
        "s2": res.s2,
        "s2_source": res.s2_source,
        "success": res.success,
        "message": res.message,
        "n_evaluations": res.n_evaluations,
        "single_changes": single_rows(single or {}),
        "files": files or {},
    }


def _fmt_se(se: float) -> str:
    return "inf" if not math.isfinite(se) else f"{100 * se:.3g} %"


def table_lines(res: UpdateResult, single: dict | None = None) -> list[str]:
    lines = ["targets (families matched by mass-weighted MAC to the nominal design's modes):"]
    lines.append(
        f"  {'target':<24} {'target Hz':>10} {'nominal Hz':>10} {'fitted Hz':>10} "
        f"{'residual':>10} {'mode':>4} {'MAC':>7} {'margin':>7}"
    )
    for r in target_rows(res):
        lines.append(
            f"  {r['target']:<24} {r['target_hz']:10.4f} {r['nominal_hz']:10.4f} "
            f"{r['fitted_hz']:10.4f} {r['residual']:10.2e} {r['mode']:4d} {r['mac']:7.4f} "
            f"{r['mac_margin']:7.4f}"
        )
    lost = [r["target"] for r in target_rows(res) if r["mac"] < SAME_MODE_MAC]
    if lost:
        lines.append(
            f"  warning: MAC < {SAME_MODE_MAC} for {', '.join(lost)}: the fitted mode is no "
            "longer the nominal family's shape, so this is not a calibration of it"
        )
    lines.append(f"estimates (SE of ln x from (J^T J)^-1 s^2, s^2 = {res.s2:.3g}, "
                 f"{res.s2_source}):")  # fmt: skip
    lines.append(
        f"  {'parameter':<10} {'nominal':>11} {'estimate':>11} {'change':>9} {'SE':>9} "
        f"{'bound':>5} determined"
    )
    for r in parameter_rows(res):
        lines.append(
            f"  {r['parameter']:<10} {r['nominal']:11.5g} {r['estimate']:11.5g} "
            f"{100 * (r['ratio'] - 1):+8.3f}% {_fmt_se(r['se_log']):>9} "
            f"{r['active_bound'] or '-':>5} {'NO' if r['undetermined'] else 'yes'}"
        )
    sv = ", ".join(f"{s:.3g}" for s in res.singular_values)
    lines.append(f"singular values of J (d rel. residual / d ln x): {sv}")
    for k, s in enumerate(res.singular_values):
        v = res.right_vectors[k]
        combo = " ".join(f"{v[i]:+.2f} ln {p}" for i, p in enumerate(res.parameters)
                         if abs(v[i]) >= 0.05)  # fmt: skip
        lines.append(f"  direction {k + 1} (s = {s:.3g}): {combo}")
    if len(res.parameters) > 1:
        corr = res.correlation
        pairs = [
            f"{res.parameters[i]}/{res.parameters[j]} {corr[i, j]:+.3f}"
            for i in range(len(res.parameters)) for j in range(i + 1, len(res.parameters))
            if np.isfinite(corr[i, j])
        ]  # fmt: skip
        lines.append(f"correlations: {', '.join(pairs) or 'n/a (undetermined)'}")
    lines.append(f"undetermined by these data: {', '.join(res.undetermined) or 'none'}; "
                 f"{res.message} ({res.n_evaluations} evaluations)")  # fmt: skip
    for name, changes in (single or {}).items():
        lines.append(f"single-parameter changes that give {name}:")
        lines.append(f"  {'parameter':<10} {'elasticity':>10} {'change':>10} {'reached':>7} "
                     f"{'MAC':>7}")  # fmt: skip
        for c in changes:
            lines.append(
                f"  {c.parameter:<10} {c.elasticity:10.4f} {100 * (c.ratio - 1):+9.3f}% "
                f"{'yes' if c.reached else 'no (' + (c.at_bound or 'stuck') + ')':>7} "
                f"{c.mac:7.4f}"
            )
    return lines


def write_outputs(
    res: UpdateResult, out_dir: Path, single: dict | None = None, model: str | None = None
) -> dict:
    """``update.parquet``/``update.csv`` (parameters), ``targets.csv``, ``single.csv`` (if
    any), ``update.png`` and the folder's ``record.json``; with ``model`` a ``unit``
    column gives each parameter's SI unit."""
    import pandas as pd
    import pyarrow as pa

    from jaxvib.store.atomic import write_table

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    params = pd.DataFrame(parameter_rows(res))
    if model is not None:
        from jaxvib.report.record import input_units

        params.insert(1, "unit", params["parameter"].map(input_units(model)))
    write_table(out_dir / "update.parquet", pa.Table.from_pandas(params, preserve_index=False),
                metadata={"jaxvib.update.s2_source": res.s2_source})  # fmt: skip
    params.to_csv(out_dir / "update.csv", index=False, float_format="%.10g")
    pd.DataFrame(target_rows(res)).to_csv(out_dir / "targets.csv", index=False,
                                          float_format="%.10g")  # fmt: skip
    files = {k: str(out_dir / k) for k in ("update.parquet", "update.csv", "targets.csv")}
    if single:
        pd.DataFrame(single_rows(single)).to_csv(out_dir / "single.csv", index=False,
                                                 float_format="%.10g")  # fmt: skip
        files["single.csv"] = str(out_dir / "single.csv")
    figure(res, out_dir / "update.png")
    files["update.png"] = str(out_dir / "update.png")
    write_update_record(res, out_dir, model, single=bool(single))
    return files


def write_update_record(res: UpdateResult, out_dir: Path, model: str | None, *,
                        single: bool) -> Path:  # fmt: skip
    """``record.json`` of a calibration: the parameter table shown, the others named."""
    from jaxvib.report.record import Column, Figure, Table, write_record

    found = ", ".join(
        f"{p} x{res.ratio[p]:.4g} ({_fmt_se(res.se_log[p])} SE)"
        for p in res.parameters if p not in res.undetermined
    )  # fmt: skip
    headline = f"calibrated to {len(res.targets)} target(s): {found or 'no parameter determined'}"
    if res.undetermined:
        headline += f"; undetermined by the targets: {', '.join(res.undetermined)}"
    worst = float(np.max(np.abs(res.residuals))) if len(res.residuals) else math.nan
    headline += f"; largest relative residual {worst:.2g}"
    columns = (
        [Column("parameter")]
        + ([Column("unit")] if model is not None else [])
        + [
            Column("nominal", "SI"),
            Column("estimate", "SI"),
            Column("ratio", "1"),
            Column("se_log", "1"),
            Column("active_bound"),
            Column("undetermined"),
        ]
    )
    tables = [
        Table(
            "update.csv",
            "calibrated parameters (SI units, per row in 'unit'): estimate, "
            "ratio to nominal, standard error of ln x (also update.parquet)",
            columns,
        ),
        Table(
            "targets.csv",
            "targets and the fitted frequencies",
            (
                Column("target"),
                Column("target_hz", "Hz"),
                Column("fitted_hz", "Hz"),
                Column("mac", "1"),
            ),
        ),
    ]
    if single:
        tables.append(
            Table(
                "single.csv",
                "one-parameter changes reaching each target",
                (Column("target"), Column("parameter"), Column("change_pct", "%")),
            )
        )
    return write_record(
        out_dir, "update", headline, model=model, tables=tables,
        figures=[Figure("update.png", "Calibrated parameters with +-1 SE, and the singular "
                        "values of the Jacobian")],
    )  # fmt: skip


def figure(res: UpdateResult, path: Path) -> None:
    """Two titled panels: each parameter's change from nominal with its +-1 SE interval
    (asymmetric: the SE is that of ln x), undetermined parameters (infinite SE) grey and
    labelled, bound-limited ones marked; and the singular values of J on an integer index
    axis, a zero singular value drawn on the panel's floor and named."""
    from matplotlib.patches import Patch
    from matplotlib.ticker import MaxNLocator

    plt = pyplot()
    names = list(res.parameters)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10.5, max(3.6, 0.45 * len(names) + 2.0)))
    ratio = np.array([res.ratio[p] for p in names])
    se = np.array([res.se_log[p] for p in names])
    finite = np.isfinite(se)
    change = 100 * (ratio - 1)
    low = np.where(finite, 100 * ratio * (1 - np.exp(-np.where(finite, se, 0))), 0.0)
    high = np.where(finite, 100 * ratio * (np.exp(np.where(finite, se, 0)) - 1), 0.0)
    colors = np.where(finite, "tab:blue", "0.6")
    y = np.arange(len(names))
    a.barh(y, change, color=colors, height=0.6)
    a.errorbar(change[finite], y[finite], xerr=[low[finite], high[finite]], fmt="none",
               ecolor="k", capsize=4, lw=1.2)  # fmt: skip
    for i, p in enumerate(names):
        notes = [] if finite[i] else ["undetermined: SE infinite"]
        if p in res.active_bounds:
            notes.append(f"at its {res.active_bounds[p]} bound")
        if notes:
            right = max(change[i] + high[i], 0.0)
            a.annotate("; ".join(notes), (right, y[i]), xytext=(4, 0),
                       textcoords="offset points", va="center", fontsize=7.5)  # fmt: skip
    a.set_yticks(y, names)
    a.invert_yaxis()
    a.axvline(0, color="k", lw=0.8)
    a.set_xlabel("change from nominal (%)")
    a.margins(x=0.35)  # room for the notes right of the bars
    a.set_title("Calibrated parameters, +-1 standard error", fontsize=10)
    a.legend(
        handles=[Patch(color="tab:blue", label="determined (bars: +-1 SE)"),
                 Patch(color="0.6", label="undetermined by the targets")],
        fontsize=7.5, loc="best",
    )  # fmt: skip
    a.grid(axis="x", alpha=0.3)
    sv = np.asarray(res.singular_values, dtype=np.float64)
    index = np.arange(1, sv.size + 1)
    positive = sv > 0
    floor = float(sv[positive].min()) * 1e-3 if positive.any() else 1e-17
    b.semilogy(index[positive], sv[positive], "o-", color="tab:blue", label="singular value")
    if (~positive).any():
        b.semilogy(index[~positive], np.full((~positive).sum(), floor), "v", color="0.4",
                   ms=8, label="zero (drawn at the floor)")  # fmt: skip
    b.xaxis.set_major_locator(MaxNLocator(integer=True))
    b.set_xlim(0.5, sv.size + 0.5)
    b.set_xlabel("singular value index")
    b.set_ylabel("singular value of J")
    b.set_title("Identifiability: a zero is a direction the targets cannot see", fontsize=10)
    b.legend(fontsize=7.5)
    b.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
