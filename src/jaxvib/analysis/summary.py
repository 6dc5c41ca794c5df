"""Summary statistics of a study's MLRF distribution: pure functions of arrays.

The usable rows (:func:`jaxvib.store.status.usable`: ``ok`` and ``mixed``, or ``ok`` alone
with ``keep_mixed=False``) enter a statistic; every other status (``unstable``,
``ambiguous``, ``no_mode``, ``solve_failed``, ``mass_not_pd``) is counted in ``excluded`` by
name, and ``statuses_used`` names the ones kept. P(MLRF < x) is the fraction of used samples
below x with a Wilson score interval
(``scipy.stats.binomtest(...).proportion_ci(method="wilson")``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

QUANTILES = (0.01, 0.05, 0.50, 0.95, 0.99)
LOW_FRAME_SHARE = 0.01  # a selected mode with < 1 % of its kinetic energy in the frame bodies
LOW_FRAME_FRACTION = 0.01  # ... in more than 1 % of the ok samples: the MLRF is not a frame mode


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
        f"in {fraction:.1%} of the ok samples the selected mode (rule {rule}) carries "
        f"< {LOW_FRAME_SHARE:.0%} of its kinetic energy in the model's frame bodies: there the "
        "MLRF is not a frame mode, and the layout cannot move it"
    )


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion k/n; (nan, nan) if n = 0."""
    from scipy.stats import binomtest

    if n <= 0:
        return (math.nan, math.nan)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def check_threshold(below: float | None) -> None:
    """Refuse a P(MLRF < x) threshold that is not a finite frequency > 0 Hz (``below=nan``
    or ``inf`` is not a question, and no MLRF is below 0 Hz)."""
    if below is not None and not (math.isfinite(below) and below > 0):
        raise ValueError(f"below must be a finite frequency > 0 Hz; got {below}")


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
) -> dict:
    """N, counts by status, MLRF mean/sd/min/max/quantiles (Hz) of the ok rows, and
    optionally P(MLRF < below) with its Wilson interval.

    ``mlrf_hz`` (n,) Hz; ``status`` (n,) status labels. An ``ok`` row whose MLRF is not a
    positive finite number is not trusted either: it is counted as ``ok_not_finite``. The
    sd is the sample sd (ddof=1); quantiles use numpy's default (linear) interpolation.
    ``frame_share`` (n,), the selected mode's frame energy share, adds ``low_frame_fraction``
    and, when it is due, a warning naming ``rule`` (its name and text) in ``warnings``.
    """
    check_threshold(below)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    mlrf = np.asarray(mlrf_hz, dtype=np.float64)
    from jaxvib.store.status import USABLE, Status, usable

    status = np.asarray(status, dtype=object).astype(str)
    used = [s.label for s in USABLE if keep_mixed or s == Status.OK]
    is_ok = usable(status, keep_mixed=keep_mixed)
    good = is_ok & np.isfinite(mlrf) & (mlrf > 0)
    values = mlrf[good]
    names, counts = np.unique(status, return_counts=True)
    by_status = {str(k): int(c) for k, c in zip(names, counts, strict=True)}
    excluded = {k: c for k, c in by_status.items() if k not in used}
    if int(np.count_nonzero(is_ok & ~good)):
        excluded["ok_not_finite"] = int(np.count_nonzero(is_ok & ~good))
    out = {
        "n": int(mlrf.size),
        "n_ok": int(values.size),
        "failed": int(mlrf.size - values.size),
        "status_counts": by_status,
        "statuses_used": used,
        "excluded": excluded,
        "mlrf_mean_hz": float(values.mean()) if values.size else math.nan,
        "mlrf_sd_hz": float(values.std(ddof=1)) if values.size > 1 else math.nan,
        "mlrf_min_hz": float(values.min()) if values.size else math.nan,
        "mlrf_max_hz": float(values.max()) if values.size else math.nan,
        "mlrf_quantiles_hz": {
            f"{q:g}": (float(np.quantile(values, q)) if values.size else math.nan)
            for q in quantiles
        },
    }
    if rule:
        out["rule"] = rule
    if frame_share is not None:
        fraction = low_frame_fraction(frame_share, good)
        out["low_frame_fraction"] = fraction
        warning = low_frame_warning(fraction, rule or "?")
        out["warnings"] = [warning] if warning else []
    if below is not None:
        k = int(np.count_nonzero(values < below))
        lo, hi = wilson_interval(k, values.size, confidence)
        out["below"] = {
            "x_hz": float(below),
            "count": k,
            "p": k / values.size if values.size else math.nan,
            "ci": [lo, hi],
            "confidence": confidence,
            "method": "wilson",
        }
    return out
