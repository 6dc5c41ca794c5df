"""The convergence history of a grown Sobol design: the table (N, index, CI half-width per
doubling), its text form and its figure."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from jaxvib.estimators.sobol import SobolResult


def convergence_rows(steps: Sequence[SobolResult]) -> list[dict]:
    """The convergence table of a grown design: one row per (N, index, input) with the
    estimate and its CI half-width, for every doubling (S2 rows name both inputs). ``n`` is
    the design's base rows, ``n_used`` those without a failed design."""
    rows = []
    for r in steps:
        base = {"n": r.n + r.n_dropped, "n_used": r.n}
        for k, name in enumerate(r.names):
            for index, value, ci in (("S1", r.s1, r.s1_ci), ("ST", r.st, r.st_ci)):
                rows.append(
                    {
                        **base,
                        "index": index,
                        "parameter": name,
                        "value": float(value[k]),
                        "halfwidth": float(ci[k, 1] - ci[k, 0]) / 2.0,
                    }
                )
        for row in r.s2_rows():
            rows.append(
                {
                    **base,
                    "index": "S2",
                    "parameter": f"{row['parameter_i']}:{row['parameter_j']}",
                    "value": row["S2"],
                    "halfwidth": (row["S2_hi"] - row["S2_lo"]) / 2.0,
                }
            )
    return rows


def convergence_lines(steps, target: float) -> list[str]:
    """The convergence table of a grown design: per doubling N, the largest S1/ST half-width
    and the index that has it, against the target."""
    lines = [
        f"convergence (target half-width {target}):",
        f"{'N':>8} {'used':>8} {'max half-width':>15}  at",
    ]
    for r in steps:
        rows = [x for x in convergence_rows([r]) if x["index"] != "S2"]
        worst = max(rows, key=lambda x: x["halfwidth"])
        lines.append(
            f"{worst['n']:>8} {worst['n_used']:>8} {worst['halfwidth']:15.4f}  "
            f"{worst['index']} {worst['parameter']}"
        )
    return lines


def write_convergence(steps, path: Path, metadata: dict) -> Path:
    """The convergence table (N, index, parameter, value, halfwidth per doubling)."""
    from jaxvib.report.table_file import write_rows

    return write_rows(convergence_rows(steps), path, metadata)


def convergence_png(steps, target: float | None, path: Path) -> Path:
    """CI half-width of every S1/ST (and S2) against N, log-log, with the target and the
    N^-1/2 slope a Monte-Carlo estimator follows."""
    import numpy as np

    from jaxvib.report.figure import pyplot, save_figure

    plt = pyplot()
    rows = convergence_rows(steps)
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    styles = {"S1": "-o", "ST": "--s", "S2": ":^"}
    for index in ("S1", "ST", "S2"):
        for name in dict.fromkeys(r["parameter"] for r in rows if r["index"] == index):
            pts = [
                (r["n"], r["halfwidth"])
                for r in rows
                if (r["index"], r["parameter"]) == (index, name)
            ]
            n, h = np.array(pts).T
            ax.plot(n, h, styles[index], ms=3, lw=1, label=f"{index} {name}")
    ns = np.array([r.n + r.n_dropped for r in steps], dtype=float)
    top = max(r["halfwidth"] for r in rows if r["n"] == ns[0])
    ax.plot(ns, top * np.sqrt(ns[0] / ns), "k-", lw=0.6, alpha=0.5, label="N^-1/2")
    if target is not None:
        ax.axhline(target, color="#cc3311", lw=1, label=f"target {target}")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("base rows N")
    ax.set_ylabel("CI half-width")
    ax.set_title("Sobol indices: CI half-width per doubling", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return save_figure(fig, path)
