"""Status of one evaluated design: the one owner of every status code and name.

The evaluator produces them; the store writes each row's as its name (a dictionary-encoded
string), so a reader never needs these integers; the analyses read them through
:func:`usable`. A vocabulary every layer shares, so it sits below all of them.
"""

from __future__ import annotations

from enum import IntEnum


class Status(IntEnum):
    """Why a design's MLRF is (or is not) a usable number.

    Statistics use ``OK`` and ``MIXED`` rows by default (:func:`usable`): a ``MIXED`` row's
    number is the rule's choice, only its confidence is weak, and a statistic without those rows
    is conditional on status ok (:mod:`jaxvib.estimators.subset`), not one of the study."""

    OK = 0
    SOLVE_FAILED = 1  # the eigenproblem gave a non-finite eigenvalue
    NO_MODE = 2  # no mode satisfies the MLRF rule
    MASS_NOT_PD = 3  # M not positive definite beyond round-off (jaxvib.core.modal.mass_resolved)
    # some eigenvalue of (K, M) not resolved above zero: <= tol * largest, with
    # tol = jaxvib.core.modal.roundoff_tolerance(n) (both models are held by springs)
    UNSTABLE = 4
    AMBIGUOUS = 5  # a tracked (mac) mode whose match is below jaxvib.core.mlrf's stated threshold
    # the rule's choice is not clearly its mode: a compliance pick whose part does not exceed
    # the rule's lead over the runner-up's, or that holds too little of its energy in the DOF
    # (jaxvib.core.mlrf); the number is that of the largest contributor, flagged
    MIXED = 6

    @property
    def label(self) -> str:
        """The name stored in Parquet (``"ok"``, ``"solve_failed"``, ...)."""
        return self.name.lower()


STATUS_NAMES: dict[int, str] = {int(s): s.label for s in Status}


USABLE = (Status.OK, Status.MIXED)


def usable(status, *, keep_mixed: bool = True):
    """Bool mask of the rows whose MLRF enters statistics: ``ok``, and ``mixed`` unless
    ``keep_mixed`` is False. ``status`` holds Status codes (ints) or their stored names."""
    import numpy as np

    status = np.asarray(status)
    wanted = USABLE if keep_mixed else (Status.OK,)
    if status.dtype.kind in "OUS":
        return np.isin(status.astype(str), [s.label for s in wanted])
    return np.isin(status, [int(s) for s in wanted])
