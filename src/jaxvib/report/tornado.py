"""Tornado chart of the MLRF's elasticities at one design (a :class:`LocalSensitivity`)."""

from __future__ import annotations

import numpy as np

from jaxvib.analysis.local import NEGLIGIBLE_ELASTICITY, LocalSensitivity
from jaxvib.report.figure import save_figure


def _rule(result: LocalSensitivity) -> str:
    name = result.rule_name or result.rule
    return result.rule if name == result.rule else f"{name} = {result.rule}"


def tornado_chart(
    result: LocalSensitivity, path, *, top: int = 15, title: str | None = None, dpi: int = 150
):
    """Horizontal bars of the ``top`` largest non-negligible elasticities, largest on top.

    A bar of length e says: +1 % in that parameter moves the MLRF by about e %. Parameters
    with |e| < ``NEGLIGIBLE_ELASTICITY`` are not drawn (no empty rows); the caption says how
    many. Returns ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [r for r in result.rows if abs(r.elasticity) >= NEGLIGIBLE_ELASTICITY]
    hidden = len(result.rows) - len(shown)
    rows = shown[: top if top and top > 0 else len(shown)][::-1]
    fig, ax = plt.subplots(figsize=(7.5, 0.32 * max(len(rows), 1) + 1.8))
    values = np.array([r.elasticity for r in rows])
    colours = ["tab:red" if v < 0 else "tab:blue" for v in values]
    ax.barh([f"{r.name} ({r.unit})" if r.unit else r.name for r in rows], values, color=colours)
    for i, v in enumerate(values):
        ax.annotate(
            f"{v:+.3f}",
            (v, i),
            xytext=(3 if v >= 0 else -3, 0),
            textcoords="offset points",
            ha="left" if v >= 0 else "right",
            va="center",
            fontsize=7,
        )
    ax.axvline(0.0, color="black", lw=0.8)
    span = float(np.max(np.abs(values))) if values.size else 1.0
    ax.set_xlim(-1.25 * span if np.any(values < 0) else 0.0, 1.25 * span)
    ax.set_xlabel("elasticity d ln(MLRF) / d ln(p)  (+1 % in p moves the MLRF by e %)")
    ax.set_title(
        title
        or f"MLRF {result.mlrf_hz:.3f} Hz, mode {result.mlrf_mode + 1} ({result.mlrf_label})\n"
        f"rule {_rule(result)}, formulation {result.formulation}",
        fontsize=9,
    )
    note = f"{len(rows)} largest of {len(shown)} parameters with |e| >= {NEGLIGIBLE_ELASTICITY:g}"
    if hidden:
        note += f"; {hidden} with |e| < {NEGLIGIBLE_ELASTICITY:g} not drawn"
    fig.text(0.01, 0.005, note, fontsize=7, color="0.35", va="bottom")
    ax.grid(axis="x", alpha=0.3)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return save_figure(fig, path, dpi=dpi)
