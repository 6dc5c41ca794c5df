"""Saving a figure: the one place that creates the folder, writes the PNG and frees the figure;
and the pieces the per-input charts share (interval error bars, the axis of one bar per input)."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """matplotlib's pyplot on the Agg backend (files only, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def ci_errors(values, ci):
    """The error-bar lengths below and above ``values`` (n) of their intervals ``ci`` (n x 2),
    as the (2, n) array matplotlib's ``errorbar`` takes."""
    import numpy as np

    return np.abs(np.vstack([values - ci[:, 0], ci[:, 1] - values]))


def per_input_axis(ax, names, title: str) -> None:
    """An axis of one bar (or group of bars) per input: each name under its bar, turned 30
    degrees, a small title and the horizontal grid lines."""
    import numpy as np

    ax.set_xticks(np.arange(len(names)), list(names), rotation=30)
    ax.set_title(title, fontsize=9)
    ax.grid(True, axis="y", alpha=0.3)


def save_figure(fig, path, *, dpi: float | None = None, palette: bool = False) -> Path:
    """Write ``fig`` to ``path`` (folders created; ``dpi`` None keeps the figure's) and close it.

    ``palette``: store the PNG with 256 colours instead of RGBA; line art (a few line colours
    and their anti-aliasing) looks the same at about 40 % of the size."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi if dpi is not None else "figure")
    plt.close(fig)
    if palette:
        from PIL import Image  # matplotlib's own dependency

        with Image.open(path) as image:
            small = image.convert("RGB").quantize(256)
        small.save(path, optimize=True)
    return path
