"""The Sobol bar chart: first-order and total indices per input with their intervals."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxvib.report.figure import pyplot, save_figure


def sobol_png(result, path: Path, *, title: str = "") -> Path:
    """S1 and ST of each input as paired bars with the bootstrap intervals as error bars,
    inputs ordered by ST (largest first). ``result``: a
    :class:`~jaxvib.estimators.sobol.SobolResult` or a
    :class:`~jaxvib.analysis.study_sensitivity.StudySensitivity`. The intervals are percentile
    intervals, so the bars are asymmetric where the bootstrap distribution is."""
    sobol = getattr(result, "sobol", result)
    order = np.argsort(-np.asarray(sobol.st))
    names = [sobol.names[i] for i in order]
    x = np.arange(len(names))
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(5.0, 0.9 * len(names) + 2.5), 4.2), dpi=120)
    width = 0.38
    for shift, key, values, ci, color in (
        (-width / 2, "S1 (first order)", sobol.s1, sobol.s1_ci, "#4477aa"),
        (width / 2, "ST (total)", sobol.st, sobol.st_ci, "#ee7733"),
    ):
        v = np.asarray(values)[order]
        lo, hi = np.asarray(ci)[order, 0], np.asarray(ci)[order, 1]
        ax.bar(x + shift, v, width, color=color, label=key)
        ax.errorbar(x + shift, v, yerr=[np.maximum(v - lo, 0), np.maximum(hi - v, 0)],
                    fmt="none", ecolor="k", capsize=3, lw=1)  # fmt: skip
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(
        x, names, rotation=30 if len(names) > 6 else 0, ha="right" if len(names) > 6 else "center"
    )
    ax.set_ylabel("Sobol index (share of Var MLRF)")
    ax.set_ylim(min(0.0, float(np.min(sobol.s1_ci)) - 0.02), max(1.0, float(np.max(sobol.st_ci))))
    ax.set_title(
        title
        or f"Sobol indices of the MLRF\nN = {sobol.n} base rows; error bars: "
        f"{sobol.confidence:.0%} bootstrap intervals",
        fontsize=10,
    )
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)
