"""The statistics robust design optimises (:mod:`jaxvib.analysis.robust`): what to optimise
(:class:`Statistic`), its sample-average value over the MLRF samples with the pathwise
gradient from the per-sample gradients (the formulas are in :mod:`jaxvib.analysis.robust`'s
doc), and the value reported on fresh rows."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

STATISTICS = ("mean", "quantile", "mean-ksd", "prob-below")


@dataclass(frozen=True)
class Statistic:
    """What to optimise: kind in STATISTICS; q (quantile), k (mean-ksd), below (prob-below)."""

    kind: str = "quantile"
    q: float = 0.05
    k: float = 2.0
    below: float = float("nan")
    bandwidth: float = float("nan")  # prob-below: logistic width h in Hz (NaN: automatic)

    @property
    def maximise(self) -> bool:
        return self.kind != "prob-below"

    def describe(self) -> str:
        if self.kind == "quantile":
            return f"{100 * self.q:g} % quantile of the MLRF (Harrell-Davis), maximised"
        if self.kind == "mean-ksd":
            return f"MLRF mean - {self.k:g} sd, maximised"
        if self.kind == "prob-below":
            return f"P(MLRF < {self.below:g} Hz), minimised"
        return "MLRF mean, maximised"


def harrell_davis_weights(n: int, q: float) -> np.ndarray:
    """Weights w_i (sum 1) of the Harrell-Davis quantile estimator for n sorted values."""
    a, b = q * (n + 1), (1.0 - q) * (n + 1)
    return np.diff(special.betainc(a, b, np.arange(n + 1) / n))


def statistic_value(stat: Statistic, f: np.ndarray, g: np.ndarray | None = None, h: float = 0.0):
    """(S, dS) of samples ``f`` (n,) with per-sample gradients ``g`` (n, d) (or None)."""
    n = len(f)
    if n < 2:
        return float("nan"), None if g is None else np.full(g.shape[1], np.nan)
    if stat.kind == "mean":
        return float(f.mean()), None if g is None else g.mean(axis=0)
    if stat.kind == "mean-ksd":
        m, s = f.mean(), f.std(ddof=1)
        dS = None
        if g is not None:
            dsd = ((f - m) @ g) / ((n - 1) * s) if s > 0 else np.zeros(g.shape[1])
            dS = g.mean(axis=0) - stat.k * dsd
        return float(m - stat.k * s), dS
    if stat.kind == "quantile":
        order = np.argsort(f, kind="stable")
        w = harrell_davis_weights(n, stat.q)
        return float(w @ f[order]), None if g is None else w @ g[order]
    if stat.kind == "prob-below":
        z = (stat.below - f) / h
        s = special.expit(z)
        return float(s.mean()), None if g is None else -((s * (1 - s)) @ g) / (n * h)
    raise ValueError(f"unknown statistic {stat.kind!r}; known: {', '.join(STATISTICS)}")


def exact_statistic(stat: Statistic, f: np.ndarray) -> float:
    """The statistic as reported on fresh rows (prob-below: the exact indicator mean)."""
    if stat.kind == "prob-below":
        return float(np.mean(f < stat.below))
    return statistic_value(stat, f)[0]
