"""Derivative-based global sensitivity measures (DGSM) and linearised variance shares.

Pure numpy functions of per-sample gradients g_i = df/dx_i drawn from the input distribution
(the engine's ``grad_<name>`` columns at the Saltelli A matrix):

    nu_i = E[g_i^2]                                              (Sobol & Kucherenko 2009)
    ST_i <= C_i nu_i / Var f                                     (Sobol & Kucherenko 2009,
                                                                  Lamboni et al. 2013)

with C_i the Poincare constant of x_i's distribution: (b - a)^2 / pi^2 for U(a, b), sigma^2
for N(mu, sigma^2) and for a normal truncated to an interval (the restriction of a Gaussian to
a convex set keeps its Poincare constant <= sigma^2, Bakry-Emery). For the other distributions
no closed-form constant is used and the bound is NaN (said so, not guessed).

The linearised variance share L_i = (E[g_i])^2 Var(x_i) / Var f is the share of Var f that the
best first-order (Taylor, mean-slope) model f ~ f0 + sum_i E[g_i] (x_i - E x_i) attributes to
x_i. For a linear f, L_i = S_i = ST_i; the bound is then ST_i C_i / Var(x_i) = 12 / pi^2 ST_i
for uniform inputs (the bound is attained only by cos-shaped f, never by a linear one).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from jaxvib.estimators.tables import per_input_frame


def poincare_constant(distribution: str, variance: float, args: Mapping[str, float]) -> float:
    """Poincare constant C (input units squared) of a one-dimensional input distribution.

    ``variance`` is the distribution's variance; ``args`` its resolved arguments (only a
    truncated normal needs them: its parent sigma under ``sd``/``sigma``/``std``/``scale``).
    NaN where no closed-form constant is known here (lognormal, triangular).
    """
    if distribution == "uniform":
        return 12.0 * float(variance) / np.pi**2  # (b - a)^2 / pi^2 with Var = (b - a)^2 / 12
    if distribution == "normal":
        return float(variance)
    if distribution == "truncnormal":
        for key in ("sd", "sigma", "std", "scale"):
            if key in args:
                return float(args[key]) ** 2
        return float("nan")
    return float("nan")


@dataclass(frozen=True)
class DgsmResult:
    """DGSM of d inputs. Arrays (d,). ``nu`` in (output unit / input unit)^2."""

    names: tuple[str, ...]
    nu: np.ndarray
    nu_se: np.ndarray  # standard error of the sample mean of g^2
    mean_gradient: np.ndarray
    bound: np.ndarray  # upper bound on ST_i (NaN where C_i is unknown)
    linear_share: np.ndarray
    output_variance: float
    n: int
    n_dropped: int

    def to_frame(self):
        """One row per input: nu, its standard error, the ST bound and the linear share."""
        columns = {
            "nu": self.nu, "nu_se": self.nu_se, "mean_gradient": self.mean_gradient,
            "bound": self.bound, "linear_share": self.linear_share,
        }  # fmt: skip
        return per_input_frame(self.names, columns, index=True)


def dgsm(
    gradients: np.ndarray,
    *,
    input_variances: Sequence[float],
    poincare: Sequence[float],
    output_variance: float,
    names: Sequence[str] | None = None,
) -> DgsmResult:
    """DGSM, Sobol-Kucherenko bounds and linear shares from gradients (N, d).

    ``gradients[k, i]`` = df/dx_i at sample k drawn from the input distribution; rows with a
    non-finite entry (failed designs) are dropped. ``input_variances`` Var(x_i);
    ``poincare`` C_i (see `poincare_constant`); ``output_variance`` Var f, e.g. the Sobol V of
    the same study.
    """
    g = np.asarray(gradients, dtype=np.float64)
    if g.ndim != 2:
        raise ValueError(f"gradients must have shape (N, d); got {g.shape}")
    d = g.shape[1]
    names = tuple(names) if names is not None else tuple(f"x{i + 1}" for i in range(d))
    var_x = np.asarray(input_variances, dtype=np.float64)
    c = np.asarray(poincare, dtype=np.float64)
    if len(names) != d or var_x.shape != (d,) or c.shape != (d,):
        raise ValueError(f"need {d} names, input variances and Poincare constants")
    if not output_variance > 0.0:
        raise ValueError(f"output variance must be > 0; got {output_variance}")
    keep = np.all(np.isfinite(g), axis=1)
    g = g[keep]
    n = g.shape[0]
    if n < 2:
        raise ValueError(f"need at least 2 finite gradient rows; got {n}")
    g2 = g * g
    nu = g2.mean(axis=0)
    mean_g = g.mean(axis=0)
    return DgsmResult(
        names=names,
        nu=nu,
        nu_se=g2.std(axis=0, ddof=1) / np.sqrt(n),
        mean_gradient=mean_g,
        bound=c * nu / output_variance,
        linear_share=mean_g**2 * var_x / output_variance,
        output_variance=float(output_variance),
        n=n,
        n_dropped=int(np.count_nonzero(~keep)),
    )
