"""Summary statistics of a study's MLRF distribution: pure functions of arrays, fed whole
(:func:`mlrf_summary`) or part by part (:class:`MlrfTally`).

The statistics use the usable rows (:func:`jaxvib.status.usable`: ``ok`` and ``mixed``
by default, ``ok`` only with ``keep_mixed=False``) whose MLRF is a positive finite number;
every other row is counted in ``excluded`` by status (``unstable``, ``ambiguous``,
``no_mode``, ``solve_failed``, ``mass_not_pd``; a usable row with a non-finite MLRF as
``<status>_not_finite``). P(MLRF < x) is the fraction of those rows below x with a Wilson
score interval (:func:`wilson_interval`). When rows are left out the summary is
conditional on the statuses used and says so (``conditional``,
:class:`jaxvib.estimators.subset.Conditional`: "conditional on status ok: N of M rows", with
the shift of each input's mean the subset causes when the inputs are given). Quantiles are
exact: the tally keeps the one float column of the rows used (8 bytes a row), nothing else.
The result is an :class:`MlrfSummary`; its ``to_dict()`` is the JSON object of the statistics.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from statistics import NormalDist
from types import MappingProxyType

import numpy as np

from jaxvib.estimators.subset import Conditional, SubsetMeans
from jaxvib.status import usable

QUANTILES = (0.01, 0.05, 0.50, 0.95, 0.99)
LOW_FRAME_SHARE = 0.01  # a selected mode with < 1 % of its kinetic energy in the frame bodies
LOW_FRAME_FRACTION = 0.01  # ... in more than 1 % of the ok samples: the MLRF is not a frame mode


@dataclass(frozen=True)
class ProbabilityBelow:
    """P(MLRF < ``x_hz``): ``count`` of the rows used below it, ``p`` = count / rows used (nan
    with none), and its ``confidence`` Wilson score interval ``ci`` = (low, high)."""

    x_hz: float
    count: int
    p: float
    ci: tuple[float, float]
    confidence: float
    method: str = "wilson"


@dataclass(frozen=True)
class MlrfSummary:
    """The MLRF statistics of a set of rows (see the module doc for which rows are used).

    ``n`` rows, ``n_used`` of them in the statistics (their statuses ``statuses_used``),
    ``n_ok`` of those ``ok``, ``failed`` = n - n_used; ``status_counts`` (status -> rows, by
    name) and ``excluded`` (status or ``<status>_not_finite`` -> rows left out); the mean, the
    sample sd (ddof=1), min, max and ``mlrf_quantiles_hz`` (level -> Hz) of the rows used, nan
    without rows; ``rule`` the MLRF rule's text ("" when unknown); ``low_frame_fraction`` (None
    without a frame-share column) with its ``warnings``; ``below``: P(MLRF < x), if asked;
    ``conditional``: None when every row was used, else what the statistics (``below``
    included) are conditional on."""

    n: int
    n_used: int
    n_ok: int
    statuses_used: tuple[str, ...]
    failed: int
    status_counts: Mapping[str, int]
    excluded: Mapping[str, int]
    mlrf_mean_hz: float
    mlrf_sd_hz: float
    mlrf_min_hz: float
    mlrf_max_hz: float
    mlrf_quantiles_hz: Mapping[float, float]
    rule: str = ""
    low_frame_fraction: float | None = None
    warnings: tuple[str, ...] = ()
    below: ProbabilityBelow | None = None
    conditional: Conditional | None = None

    def __post_init__(self) -> None:
        for name in ("status_counts", "excluded", "mlrf_quantiles_hz"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))
        object.__setattr__(self, "statuses_used", tuple(self.statuses_used))
        object.__setattr__(self, "warnings", tuple(self.warnings))

    def to_dict(self) -> dict:
        """The statistics as one JSON object: ``rule`` only when known, ``low_frame_fraction``
        and ``warnings`` only with a frame-share column, ``below`` only when asked;
        ``conditional`` null when every row was used."""
        out = {
            "n": self.n,
            "n_used": self.n_used,
            "n_ok": self.n_ok,
            "statuses_used": list(self.statuses_used),
            "failed": self.failed,
            "status_counts": dict(self.status_counts),
            "excluded": dict(self.excluded),
            "mlrf_mean_hz": self.mlrf_mean_hz,
            "mlrf_sd_hz": self.mlrf_sd_hz,
            "mlrf_min_hz": self.mlrf_min_hz,
            "mlrf_max_hz": self.mlrf_max_hz,
            "mlrf_quantiles_hz": {f"{q:g}": v for q, v in self.mlrf_quantiles_hz.items()},
            "conditional": None if self.conditional is None else self.conditional.to_dict(),
        }
        if self.rule:
            out["rule"] = self.rule
        if self.low_frame_fraction is not None:
            out["low_frame_fraction"] = self.low_frame_fraction
            out["warnings"] = list(self.warnings)
        if self.below is not None:
            b = self.below
            out["below"] = {
                "x_hz": b.x_hz,
                "count": b.count,
                "p": b.p,
                "ci": list(b.ci),
                "confidence": b.confidence,
                "method": b.method,
                "conditional": None if self.conditional is None else self.conditional.label,
            }
        return out


def low_frame_fraction(frame_share: np.ndarray, ok: np.ndarray) -> float:
    """Fraction of the ok samples whose selected mode has < LOW_FRAME_SHARE frame energy."""
    ok = np.asarray(ok, dtype=bool)
    share = np.asarray(frame_share, dtype=np.float64)
    n = int(np.count_nonzero(ok))
    return float(np.count_nonzero(ok & (share < LOW_FRAME_SHARE))) / n if n else 0.0


def low_frame_warning(fraction: float, rule: str) -> str | None:
    """The warning for a rule whose mode is rarely a frame mode (None when it is not due)."""
    if fraction <= LOW_FRAME_FRACTION:
        return None
    return (
        f"in {fraction:.1%} of the samples the selected mode (rule {rule}) carries "
        f"< {LOW_FRAME_SHARE:.0%} of its kinetic energy in the model's frame bodies: there the "
        "MLRF is not a frame mode, and the layout cannot move it"
    )


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion k/n; (nan, nan) if n = 0.

    The closed form (scipy's ``binomtest(k, n).proportion_ci(method="wilson")``, which the
    tests compare it with), written out so that a summary does not import scipy.stats."""
    if n <= 0:
        return (math.nan, math.nan)
    z = NormalDist().inv_cdf(0.5 + 0.5 * confidence)
    p = k / n
    t = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / t
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / t
    # at k = 0 (k = n) the lower (upper) end is 0 (1) exactly; the difference rounds near it
    lo = 0.0 if k == 0 else max(centre - half, 0.0)
    hi = 1.0 if k == n else min(centre + half, 1.0)
    return (lo, hi)


def check_threshold(below: float | None) -> None:
    """Refuse a P(MLRF < x) threshold that is not a finite frequency > 0 Hz (``below=nan``
    or ``inf`` is not a question, and no MLRF is below 0 Hz)."""
    if below is not None and not (math.isfinite(below) and below > 0):
        raise ValueError(f"below must be a finite frequency > 0 Hz; got {below}")


class MlrfTally:
    """:func:`mlrf_summary` fed part by part: ``add`` each part's arrays, then ``summary``.

    Holds the counts by status, the MLRF values of the rows used and the count of those whose
    selected mode has < LOW_FRAME_SHARE frame energy; a part's arrays are not kept."""

    def __init__(self, *, keep_mixed: bool = True):
        self.keep_mixed = keep_mixed
        self.counts: dict[str, int] = {}
        self.not_finite: dict[str, int] = {}
        self.values: list[np.ndarray] = []
        self.n = 0
        self.low_frame = 0
        self.with_share = False
        self.means = SubsetMeans()

    def add(self, mlrf_hz, status, frame_share=None, inputs=None) -> None:
        """One part: ``mlrf_hz`` (n,) Hz, ``status`` (n,) status names, ``frame_share`` (n,)
        the selected mode's frame energy share or None, ``inputs`` (name -> (n,)) the varied
        inputs' values or None (for the mean shifts of a conditional summary)."""
        mlrf = np.asarray(mlrf_hz, dtype=np.float64)
        status = np.asarray(status, dtype=object).astype(str)
        if status.shape != mlrf.shape:
            raise ValueError(f"status has shape {status.shape}, mlrf_hz {mlrf.shape}")
        names, counts = np.unique(status, return_counts=True)
        for name, count in zip(names, counts, strict=True):
            self.counts[str(name)] = self.counts.get(str(name), 0) + int(count)
        wanted = usable(status, keep_mixed=self.keep_mixed)
        good = wanted & np.isfinite(mlrf) & (mlrf > 0)
        for name in np.unique(status[wanted & ~good]):
            key = f"{name}_not_finite"
            self.not_finite[key] = self.not_finite.get(key, 0) + int(
                np.count_nonzero(wanted & ~good & (status == name))
            )
        self.values.append(mlrf[good])
        self.means.add(inputs or {}, good)
        self.n += mlrf.size
        if frame_share is not None:
            self.with_share = True
            share = np.asarray(frame_share, dtype=np.float64)
            self.low_frame += int(np.count_nonzero(good & (share < LOW_FRAME_SHARE)))

    def summary(
        self,
        *,
        below: float | None = None,
        confidence: float = 0.95,
        quantiles: Sequence[float] = QUANTILES,
        rule: str = "",
    ) -> MlrfSummary:
        """The statistics of every part added, as :func:`mlrf_summary` gives them."""
        check_threshold(below)
        if not 0.0 < confidence < 1.0:
            raise ValueError(f"confidence must be in (0, 1); got {confidence}")
        values = np.concatenate(self.values) if self.values else np.empty(0)
        used = ("ok", "mixed") if self.keep_mixed else ("ok",)
        by_status = dict(sorted(self.counts.items()))
        excluded = {k: c for k, c in by_status.items() if k not in used}
        excluded.update(self.not_finite)
        fraction, warnings = None, ()
        if self.with_share:
            fraction = self.low_frame / values.size if values.size else 0.0
            warning = low_frame_warning(fraction, rule or "?")
            warnings = (warning,) if warning else ()
        prob = None
        if below is not None:
            k = int(np.count_nonzero(values < below))
            prob = ProbabilityBelow(
                x_hz=float(below),
                count=k,
                p=k / values.size if values.size else math.nan,
                ci=wilson_interval(k, values.size, confidence),
                confidence=confidence,
            )
        return MlrfSummary(
            n=self.n,
            n_used=int(values.size),
            n_ok=by_status.get("ok", 0) - self.not_finite.get("ok_not_finite", 0),
            statuses_used=used,
            failed=int(self.n - values.size),
            status_counts=by_status,
            excluded=excluded,
            mlrf_mean_hz=float(values.mean()) if values.size else math.nan,
            mlrf_sd_hz=float(values.std(ddof=1)) if values.size > 1 else math.nan,
            mlrf_min_hz=float(values.min()) if values.size else math.nan,
            mlrf_max_hz=float(values.max()) if values.size else math.nan,
            mlrf_quantiles_hz={
                float(q): (float(np.quantile(values, q)) if values.size else math.nan)
                for q in quantiles
            },
            rule=rule,
            low_frame_fraction=fraction,
            warnings=warnings,
            below=prob,
            conditional=self.means.conditional(used),
        )


def mlrf_summary(
    mlrf_hz: np.ndarray,
    status: Sequence[str] | np.ndarray,
    *,
    below: float | None = None,
    confidence: float = 0.95,
    quantiles: Sequence[float] = QUANTILES,
    frame_share: np.ndarray | None = None,
    rule: str = "",
    keep_mixed: bool = True,
    inputs: dict | None = None,
) -> MlrfSummary:
    """The :class:`MlrfSummary` of one set of rows: N, counts by status, MLRF
    mean/sd/min/max/quantiles (Hz) of the rows used (see the module doc), and optionally
    P(MLRF < below) with its Wilson interval.

    ``mlrf_hz`` (n,) Hz; ``status`` (n,) status labels. ``n_used`` rows enter the
    statistics (``statuses_used``), ``n_ok`` of them ``ok``; ``failed`` = n - n_used. The
    sd is the sample sd (ddof=1); quantiles use numpy's default (linear) interpolation.
    ``frame_share`` (n,), the selected mode's frame energy share, adds ``low_frame_fraction``
    (of the rows used) and, when it is due, a warning naming ``rule`` in ``warnings``;
    ``inputs`` (name -> (n,)) adds the input mean shifts to a conditional summary.
    """
    check_threshold(below)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    tally = MlrfTally(keep_mixed=keep_mixed)
    tally.add(mlrf_hz, status, frame_share, inputs)
    return tally.summary(below=below, confidence=confidence, quantiles=quantiles, rule=rule)
