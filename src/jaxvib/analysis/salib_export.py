"""jaxvib's Sobol indices as SALib's ``ResultDict`` (what ``SALib.analyze.sobol.analyze``
returns), so SALib's ``to_df()`` and ``plot()`` and code written for SALib read them.

``S1_conf`` and ``ST_conf`` are half-widths, as in SALib; jaxvib's intervals are bootstrap
percentile intervals, so the half-width is half the interval's width (SALib's is z times the
bootstrap sd: the two agree where the bootstrap distribution is symmetric). The interval ends
themselves are kept as ``S1_ci`` and ``ST_ci`` (d, 2).
"""

from __future__ import annotations

from types import MethodType

import numpy as np

from jaxvib.analysis.study_sensitivity import StudySensitivity
from jaxvib.estimators.sobol import SobolResult


def to_salib(result: SobolResult | StudySensitivity, problem: dict | None = None):
    """A :class:`~jaxvib.estimators.sobol.SobolResult` or a
    :class:`~jaxvib.analysis.study_sensitivity.StudySensitivity` as a SALib ``ResultDict``.

    ``problem``: the SALib problem the indices belong to (default: one built from the names),
    kept as ``.problem`` like SALib does; its names must be the result's."""
    try:
        from SALib.util import ResultDict
    except ImportError:
        raise ImportError(
            "to_salib needs SALib, which is not installed: pip install SALib"
        ) from None

    sobol = result.sobol if isinstance(result, StudySensitivity) else result
    names = list(sobol.names)
    if problem is None:
        problem = {"num_vars": len(names), "names": names}
    elif list(problem.get("names", ())) != names:
        raise ValueError(
            f"problem names {list(problem.get('names', ()))} are not the result's {names}"
        )
    s1_ci, st_ci = np.asarray(sobol.s1_ci), np.asarray(sobol.st_ci)
    out = ResultDict(
        S1=np.asarray(sobol.s1, dtype=np.float64),
        S1_conf=(s1_ci[:, 1] - s1_ci[:, 0]) / 2.0,
        ST=np.asarray(sobol.st, dtype=np.float64),
        ST_conf=(st_ci[:, 1] - st_ci[:, 0]) / 2.0,
        S1_ci=s1_ci,
        ST_ci=st_ci,
    )
    out.problem = problem
    out.to_df = MethodType(_to_df, out)
    out.conf_level = sobol.confidence
    return out


def _to_df(self):
    """``[total, first]`` DataFrames indexed by name, as SALib's Sobol ``to_df`` gives."""
    import pandas as pd

    names = self.problem["names"]
    return [
        pd.DataFrame({"ST": self["ST"], "ST_conf": self["ST_conf"]}, index=names),
        pd.DataFrame({"S1": self["S1"], "S1_conf": self["S1_conf"]}, index=names),
    ]
