"""Everything ``jaxvib reliability`` writes into its folder: the tables
(:func:`jaxvib.report.reliability.write_reliability`), the figure and the folder's
``record.json`` with its headline (the recommended estimate of each threshold)."""

from __future__ import annotations

from pathlib import Path

from jaxvib.report.record import Column, Figure, Table, write_record
from jaxvib.report.reliability.tables import SYMBOL, reliability_png, write_reliability
from jaxvib.report.reliability.tables import _fmt_p as format_p  # the tables' P format, shared


def write_reliability_outputs(res, out_dir: Path, study, *, fmt: str = "parquet") -> dict:
    """The tables (:func:`write_reliability`), the figure and the folder's ``record.json``;
    returns the files (key -> path) as the JSON output names them."""
    out_dir = Path(out_dir)
    written = write_reliability(res, out_dir / f"reliability.{fmt}")
    files = dict(zip(("table", "importance", "regions"), map(str, written), strict=False))
    files["png"] = str(reliability_png(res, out_dir / "reliability.png"))
    names = [Path(p).name for p in written]
    tables = [Table(names[0], "P(MLRF " + SYMBOL[res.rows[0].direction] + " F) by every "
                    "method (CI: Wilson, bootstrap or Au-Beck; bounds: FORM-multi's Ditlevsen "
                    "bounds, no confidence interval)",
                    METHOD_COLUMNS)]  # fmt: skip
    tables.append(
        Table(
            names[1],
            "FORM importance factors and design point per input",
            (
                Column("threshold_hz", "Hz"),
                Column("input"),
                Column("alpha", "1"),
                Column("importance", "1"),
                Column("u_star", "1"),
            ),
        )
    )
    if len(names) > 2:
        tables.append(
            Table(
                names[2],
                "failure regions of the recommended sampler",
                (Column("threshold_id"), Column("method"), Column("region")),
            )
        )
    figure = Figure("reliability.png", "Failure probability against the threshold: the MC "
                    "curve, FORM and importance sampling with their intervals")  # fmt: skip
    write_record(out_dir, "reliability", reliability_headline(res), study=study,
                 tables=tables, figures=[figure])  # fmt: skip
    return files


METHOD_COLUMNS = tuple(
    Column(name, unit, ci)
    for name, unit, ci in (
        ("threshold_hz", "Hz", None), ("method", "", None), ("p", "1", ("ci_lo", "ci_hi")),
        ("bounds_lo", "1", None), ("bounds_hi", "1", None), ("beta", "1", None),
        ("solver_calls", "", None), ("converged", "", None), ("recommended", "", None),
    )
)  # fmt: skip


SAMPLERS = {"nais": "NAIS", "subset": "subset simulation"}


def reliability_headline(res) -> str:
    """The recommended estimate of each threshold (NAIS or subset; else MC, else FORM)."""
    parts = []
    for r in res.rows:
        best = r.recommended
        if best is not None and best is not r.mc:  # NAIS or subset simulation
            name = SAMPLERS.get(best.method, best.method) + " (recommended)"
        elif r.mc is not None:  # the recommended estimate falls back to MC
            best, name = r.mc, f"MC ({r.mc.count} of {r.mc.n})"
        elif r.form is not None:
            best, name = r.form, f"FORM (beta {r.form.beta:.3g}; no interval)"
        else:
            parts.append(f"P(MLRF {SYMBOL[r.direction]} {r.threshold:.4g} Hz): no estimate")
            continue
        ci = getattr(best, "ci", None)
        interval = f" [{format_p(ci[0])}, {format_p(ci[1])}]" if ci is not None else ""
        parts.append(f"P(MLRF {SYMBOL[r.direction]} {r.threshold:.4g} Hz) = "
                     f"{format_p(best.p)}{interval} by {name}")  # fmt: skip
    return "; ".join(parts) + f" (study seed {res.seed})"
