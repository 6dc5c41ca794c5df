"""What the analyses of a finished run's rows share: the columns they need, checked before
any work, and the float64 arrays they read from a results frame (the store's columns)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd


def require_columns(
    frame: pd.DataFrame, columns: Sequence[str], directory: str, *, gradients: bool = False
) -> None:
    """A ValueError naming the ``directory`` (or "results") and every column of ``columns``
    the frame lacks; with ``gradients``, a missing ``grad_*`` column adds how to store them."""
    missing = [c for c in columns if c not in frame.columns]
    if not missing:
        return
    hint = ""
    if gradients and any(c.startswith("grad_") for c in missing):
        hint = " (the run stored no gradients: set [outputs] gradients = true)"
    raise ValueError(f"{directory or 'results'}: no column(s) {', '.join(missing)}{hint}")


def column_matrix(frame: pd.DataFrame, columns: Sequence[str]) -> np.ndarray:
    """The ``columns`` of ``frame`` side by side, float64 (n, len(columns))."""
    return np.column_stack([frame[c].to_numpy(dtype=np.float64) for c in columns])
