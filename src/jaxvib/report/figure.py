"""Saving a figure: the one place that creates the folder, writes the PNG and frees the figure."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """matplotlib's pyplot on the Agg backend (files only, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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
