"""Given-data indices of a finished run's rows (``jaxvib analyse``): the rows statistics use
(:func:`jaxvib.status.usable`), with the ``mixed`` rows kept and dropped, through
:func:`jaxvib.estimators.given_data.given_data_indices`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from jaxvib.analysis.frames import column_matrix, require_columns
from jaxvib.estimators.given_data import GivenDataResult, given_data_indices
from jaxvib.estimators.subset import Conditional, conditional_of
from jaxvib.status import Status, usable
from jaxvib.study import Study

if TYPE_CHECKING:
    import pandas as pd


@dataclass(frozen=True)
class RunGivenData:
    """Given-data indices of a finished run's MLRF: with the ``mixed`` rows kept (the
    default statistic) and with them dropped (None when the run has no mixed row: the two
    are then the same rows). ``conditional_kept`` / ``conditional_dropped``: what each is
    conditional on, with the input mean shifts (None where it uses every row)."""

    directory: str
    kept: GivenDataResult
    dropped: GivenDataResult | None
    n_rows: int
    n_mixed: int
    excluded: dict[str, int]  # reason -> rows left out of both
    correlated: bool
    design: str
    study_hash: str
    model: str
    rule: str
    conditional_kept: Conditional | None = None
    conditional_dropped: Conditional | None = None

    def to_frame(self):
        """One row per (input, rows): ``rows`` is "ok+mixed" or "ok"."""
        import pandas as pd

        parts = [self.kept.to_frame().assign(rows="ok+mixed", n=self.kept.n)]
        if self.dropped is not None:
            parts.append(self.dropped.to_frame().assign(rows="ok", n=self.dropped.n))
        return pd.concat(parts, ignore_index=True)

    def metadata(self) -> dict[str, str]:
        k = self.kept
        return {
            "directory": self.directory,
            "study_hash": self.study_hash,
            "model": self.model,
            "rule": self.rule,
            "design": self.design,
            "correlated": str(self.correlated).lower(),
            "n_rows": str(self.n_rows),
            "n_mixed": str(self.n_mixed),
            "excluded": ", ".join(f"{r} {v}" for r, v in self.excluded.items()),
            "n_classes": str(k.n_classes),
            "n_hsic_rows": str(k.n_hsic_rows),
            "n_hsic_subsets": str(k.hsic_subsets),
            "n_boot": str(k.n_boot),
            "confidence": repr(k.confidence),
            "estimators": "S1 by rank partition (Plischke-Borgonovo-Smith 2013, ANOVA-corrected)"
            ", delta (Plischke et al. 2013 eq. 26, bootstrap bias reduction), R2-HSIC (Gaussian "
            "kernels, U-statistic, permutation p-value)",
        }


def given_data_frame(
    frame: pd.DataFrame, study: Study, *, directory: str = "", seed: int | None = None, **kw
) -> RunGivenData:
    """:class:`RunGivenData` of a results frame (the store's columns) of ``study``; ``kw`` go
    to :func:`given_data_indices`. Rows that are not usable (status other than ok and mixed)
    or have a non-finite input or MLRF are left out and counted."""
    names = study.varied_names
    require_columns(frame, [*names, "mlrf_hz", "status"], directory)
    x = column_matrix(frame, names)
    y = frame["mlrf_hz"].to_numpy(dtype=np.float64)
    status = frame["status"].astype(str).to_numpy()
    use = usable(status)
    finite = np.isfinite(y) & np.all(np.isfinite(x), axis=1)
    excluded = {
        "not usable": int(np.count_nonzero(~use)),
        "non-finite": int(np.count_nonzero(use & ~finite)),
    }
    use &= finite
    mixed = status == Status.MIXED.label
    seed = int(study.seed) if seed is None else int(seed)

    def indices(rows):
        if np.count_nonzero(rows) < 20:
            raise ValueError(
                f"{directory or 'results'}: {np.count_nonzero(rows)} usable rows; given-data "
                f"indices need at least 20 (excluded: {excluded})"
            )
        return given_data_indices(x[rows], y[rows], names=names, seed=seed, **kw)

    n_mixed = int(np.count_nonzero(use & mixed))
    columns = {n: x[:, i] for i, n in enumerate(names)}
    return RunGivenData(
        directory=directory,
        kept=indices(use),
        dropped=indices(use & ~mixed) if n_mixed else None,
        n_rows=len(frame),
        n_mixed=n_mixed,
        conditional_kept=conditional_of(columns, use, ("ok", "mixed"), "rows"),
        conditional_dropped=conditional_of(columns, use & ~mixed, ("ok",), "rows")
        if n_mixed
        else None,
        excluded=excluded,
        correlated=study.correlation is not None,
        design=study.design,
        study_hash=study.content_hash(),
        model=study.model,
        rule=study.rule,
    )
