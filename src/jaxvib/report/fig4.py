"""Fig. 4 of the paper as a designer would show it: one panel per Table III sweep.

Each panel has two stacked plots over the same swept input. Above: the paper's points, the
best single reading the whole search found for that sweep, and the model's other presets (the
number-matching reading, if the model has one), on one MLRF axis. Below, in a strip of its own
with its own labelled axis: the model's default MLRF rule, whose mode can sit an order of
magnitude below the paper's points (on a shared axis it would be drawn flat; on a second
y-axis of the same plot it read as if it were on the first). At most four curves in all, each
at the formulation and reading named in the legend. The full comparison of every rule is a
table in REPORT.md, not more curves.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from jaxvib.report.figure import save_figure

MAX_CURVES = 4
STYLES = (
    {"color": "tab:blue", "lw": 2.0, "ls": "-"},
    {"color": "tab:orange", "lw": 2.0, "ls": "--"},
    {"color": "tab:green", "lw": 1.6, "ls": "-."},
    {"color": "tab:purple", "lw": 1.6, "ls": ":"},
)


def panel_curves(run, model, sweep) -> list[tuple[str, str, str, str]]:
    """``(legend, rule, reading, formulation)`` of the curves of one panel, at most four."""
    best = run.summary.set_index("sweep").loc[sweep.name]
    form = run.default_formulation
    out = [
        (f"default: {run.default_rule}", run.default_rule, sweep.default_reading, form),
        (
            f"best: {best['best_rule']} ({best['best_reading']}, {best['best_formulation']}; "
            f"{best['best_mean_rel_err']:.1%})",
            best["best_rule"],
            best["best_reading"],
            best["best_formulation"],
        ),
    ]
    for name in model.presets:
        if len(out) < MAX_CURVES and name != run.default_rule and name in run.rules:
            out.append((f"preset: {name}", name, sweep.default_reading, form))
    return out


def _default_axis(ax, hz: np.ndarray, color: str) -> None:
    """The axis of the default rule's strip: limits from its own curve (10 % margin each side,
    from 0 where the curve is near it), in the curve's colour, so its trend is readable."""
    finite = hz[np.isfinite(hz)] if hz.size else hz
    if finite.size:
        low, high = float(finite.min()), float(finite.max())
        pad = 0.1 * max(high - low, 0.05 * abs(high), 1e-12)
        ax.set_ylim(max(low - pad, 0.0) if low - pad < 0.25 * high else low - pad, high + pad)
    ax.set_ylabel("default rule\n(Hz, own scale)", color=color, fontsize=8)
    ax.tick_params(axis="y", colors=color, labelsize=8)
    for side in ("left", "top", "bottom", "right"):
        ax.spines[side].set_color(color)


def draw_panel(ax, default_ax, run, model, sweep) -> None:
    """One sweep: the paper and the other rules on ``ax``, the default rule alone on
    ``default_ax`` (the strip below, sharing the x axis), one legend for both."""
    order = sweep.values.argsort()
    top = float(sweep.paper_hz.max())
    handles = []
    for i, (style, (label, rule, reading, formulation)) in enumerate(
        zip(STYLES, panel_curves(run, model, sweep), strict=False)
    ):
        hz = run.curve(sweep.name, reading, formulation, rule)
        target = default_ax if i == 0 else ax
        label = f"{label} (lower strip, own scale)" if i == 0 else label
        (line,) = target.plot(sweep.values[order], hz[order], marker=".", label=label, **style)
        handles.append(line)
        if i == 0:
            _default_axis(default_ax, hz, style["color"])
        elif hz.size and np.isfinite(hz).any():
            top = max(top, float(np.nanmax(hz)))
    handles.insert(
        0, ax.plot(sweep.values, sweep.paper_hz, "ko", ms=6, label="paper, Table III", zorder=5)[0]
    )
    ax.set_title(sweep.label, fontsize=10)
    ax.set_ylabel("MLRF (Hz): paper and the other rules", fontsize=9)
    ax.set_ylim(0.0, 1.08 * top)
    ax.tick_params(axis="x", labelbottom=False)
    ax.grid(alpha=0.3)
    default_ax.grid(alpha=0.3)
    default_ax.set_xlabel(f"{sweep.name} ({sweep.unit.split(' ')[0]})", fontsize=9)
    # below the strip, so no legend hides a paper point
    default_ax.legend(
        handles=handles, fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.45),
        frameon=False,
    )  # fmt: skip


def fig4(path: Path, run, model, sweeps, *, dpi: int = 150) -> Path:
    """Write the figure (PNG at ``dpi``); returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(sweeps)
    cols = 3 if n > 4 else max(n, 1)
    rows = math.ceil(n / cols)
    height = 7.0 * rows
    fig = plt.figure(figsize=(5.4 * cols, height))
    outer = fig.add_gridspec(rows, cols, hspace=0.55, wspace=0.3)
    for k, sweep in enumerate(sweeps.values()):
        inner = outer[k // cols, k % cols].subgridspec(2, 1, height_ratios=(3.0, 1.1), hspace=0.08)
        ax = fig.add_subplot(inner[0])
        draw_panel(ax, fig.add_subplot(inner[1], sharex=ax), run, model, sweep)
    fig.suptitle(
        f"Table III / Fig. 4 re-run with jaxvib (model {model.name}; default formulation "
        f"{run.default_formulation}); dots: the paper's points",
        fontsize=11,
        y=1 - 0.3 / height,
    )
    # room at the foot for the last row's legends (about 1.6 in), at the head for the title
    fig.subplots_adjust(left=0.06, right=0.98, top=1 - 0.9 / height, bottom=1.6 / height)
    return save_figure(fig, path, dpi=dpi, palette=True)  # six panels of line art
