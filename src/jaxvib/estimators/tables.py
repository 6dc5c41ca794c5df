"""What the sensitivity estimators' per-input tables share: one row per input, named by
``parameter``, and each interval as two end columns (``<name>_lo``, ``<name>_hi``)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np


def ends(ci: np.ndarray, name: str = "") -> dict[str, np.ndarray]:
    """The two end columns of intervals ``ci`` (d, 2): ``name_lo``, ``name_hi`` (``lo``,
    ``hi`` without a name)."""
    prefix = f"{name}_" if name else ""
    return {f"{prefix}lo": ci[:, 0], f"{prefix}hi": ci[:, 1]}


def estimate(name: str, value: np.ndarray, ci: np.ndarray) -> dict[str, np.ndarray]:
    """An estimate's column followed by its interval's ends."""
    return {name: value, **ends(ci, name)}


def per_input_frame(names: Sequence[str], columns: Mapping, *, index: bool = False):
    """One row per input: ``parameter`` as the first column, or as the index (``index``: the
    tables that were published that way keep it), then ``columns`` in order."""
    import pandas as pd

    if index:
        return pd.DataFrame(dict(columns), index=pd.Index(list(names), name="parameter"))
    return pd.DataFrame({"parameter": list(names), **columns})
