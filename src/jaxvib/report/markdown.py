"""GitHub-flavoured markdown tables from pandas frames (no extra dependency)."""

from __future__ import annotations


def md_table(frame, floatfmt: str = ".4g") -> str:
    """A pandas frame as a GitHub markdown table; floats formatted with ``floatfmt``."""
    cols = list(frame.columns)
    lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        cells = [format(v, floatfmt) if isinstance(v, float) else str(v) for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
