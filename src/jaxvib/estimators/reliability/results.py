"""What the reliability estimators' results share: the one-row ``to_frame`` with its interval
columns, the failure-region accessors of the sampling methods, the single-design-point caveat
of FORM and importance sampling, and the normal interval of an estimate and its standard
error."""

from __future__ import annotations

from scipy import stats

from jaxvib.estimators.reliability.regions import regions_frame

SINGLE_POINT_WARNING = (
    "one design point: P counts only the failure region around it; where the failure set has "
    "other regions P is too low and no interval shows it (use multi-start FORM, subset "
    "simulation or NAIS)"
)


def one_row_frame(row: dict):
    """A one-row pandas DataFrame of ``row`` (its keys the columns, in order)."""
    import pandas as pd

    return pd.DataFrame([row])


def interval_columns(result) -> dict:
    """The leading columns of an estimate with an interval: method, p, ci_lo, ci_hi, cov."""
    return {
        "method": result.method,
        "p": result.p,
        "ci_lo": result.ci[0],
        "ci_hi": result.ci[1],
        "cov": result.cov,
    }


def normal_ci(p: float, se: float, confidence: float) -> tuple[float, float]:
    """p -+ z se, the lower end clipped at 0 (a probability)."""
    z = float(stats.norm.ppf(0.5 + confidence / 2.0))
    return (max(0.0, p - z * se), p + z * se)


class RegionsOfHits:
    """For a result with ``regions``: how many were found, and their table."""

    @property
    def regions_found(self) -> int:
        return len(self.regions)

    def regions_frame(self):
        import pandas as pd

        return pd.DataFrame(regions_frame(self.regions))


class OneDesignPoint:
    """For a result that sees one failure region (FORM, IS at its design point)."""

    regions_found = 1

    @property
    def warnings(self) -> tuple[str, ...]:
        return (SINGLE_POINT_WARNING,)
