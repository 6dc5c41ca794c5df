"""FORM from several starts: every distinct design point of a limit state and the series-system
bounds of their linearisations (Ditlevsen 1979, "Narrow reliability bounds for structural
systems", J. Struct. Mech. 7). Pure numpy on a limit-state callable (see
:mod:`.form`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special, stats

from jaxvib.estimators.reliability.form import (
    SINGLE_POINT_WARNING,
    FormResult,
    LimitState,
    form_ihlrf,
)


@dataclass(frozen=True)
class MultiFormResult:
    """FORM from several starts: every distinct converged design point (most probable first)
    and the series system of their linearisations, failure = union_i {alpha_i . u >= beta_i}.

    ``bounds``: Ditlevsen's bounds of the union (with the bivariate normal probabilities
    P_ij = Phi_2(-beta_i, -beta_j; alpha_i . alpha_j)); ``simple_bounds``: [max P_i, sum P_i];
    ``p``: the second-order inclusion-exclusion sum P_i - sum P_ij clipped into ``bounds``
    (exact for two points).
    """

    points: tuple[FormResult, ...]
    p: float
    bounds: tuple[float, float]
    simple_bounds: tuple[float, float]
    correlation: np.ndarray  # (m, m) alpha_i . alpha_j
    pair_tails: np.ndarray  # (m, m) P_ij, zero diagonal
    starts: int
    solver_calls: int
    failed_starts: tuple[str, ...]  # the messages of starts that did not converge

    @property
    def regions_found(self) -> int:
        return len(self.points)

    @property
    def warnings(self) -> tuple[str, ...]:
        """Every start that failed (and, with none converged, that P and its bounds are
        undefined), then the one-design-point caveat where only one point was found."""
        out = []
        if not self.points:
            out.append(
                f"no design point: all {self.starts} starts failed"
                + (f" ({'; '.join(sorted(set(self.failed_starts)))})" if self.failed_starts else "")
                + "; P and its bounds are undefined"
            )
        elif self.failed_starts:
            out.append(
                f"{len(self.failed_starts)} of {self.starts} starts did not converge "
                f"({'; '.join(sorted(set(self.failed_starts)))}): a region they aimed at may lack "
                "its design point"
            )
        if len(self.points) == 1:
            out.append(SINGLE_POINT_WARNING)
        return tuple(out)

    def to_frame(self):
        import pandas as pd

        return pd.DataFrame(
            [
                {
                    "point": i,
                    "beta": f.beta,
                    "p": f.p,
                    "iterations": f.iterations,
                    "solver_calls": f.solver_calls,
                    **{f"u{j}": float(v) for j, v in enumerate(f.u_star)},
                }
                for i, f in enumerate(self.points)
            ]
        )


def bivariate_tail(b1: float, b2: float, rho: float) -> float:
    """P(Z1 >= b1, Z2 >= b2) for standard normals with correlation rho, by one quadrature
    of phi(t) Phi((rho t - b2) / sqrt(1 - rho^2)) over t >= b1: accurate in the far tail,
    where 1 - Phi_2 by scipy's multivariate CDF loses everything to cancellation."""
    from scipy import integrate

    if rho >= 1.0 - 1e-12:
        return float(special.ndtr(-max(b1, b2)))
    if rho <= -1.0 + 1e-12:
        return float(max(0.0, special.ndtr(-b1) - special.ndtr(b2)))
    s = np.sqrt(1.0 - rho * rho)
    val, _ = integrate.quad(
        lambda t: stats.norm.pdf(t) * special.ndtr((rho * t - b2) / s),
        b1,
        np.inf,
        epsabs=0.0,
        epsrel=1e-10,
        limit=200,
    )
    return float(val)


def series_bounds(points) -> tuple:
    """(p, Ditlevsen bounds, simple bounds, correlation, P_ij) of the union of the linearised
    failure sets of FORM results ``points`` (sorted by P, largest first)."""
    m = len(points)
    pi = np.array([f.p for f in points])
    alpha = np.array([f.alpha for f in points])
    corr = alpha @ alpha.T if m else np.zeros((0, 0))
    pij = np.zeros((m, m))
    for i in range(m):
        for j in range(i):
            pij[i, j] = pij[j, i] = bivariate_tail(points[i].beta, points[j].beta, corr[i, j])
    if m == 0:
        return float("nan"), (float("nan"),) * 2, (float("nan"),) * 2, corr, pij
    lower = pi[0] + sum(max(0.0, pi[i] - pij[i, :i].sum()) for i in range(1, m))
    upper = pi.sum() - sum(pij[i, :i].max() for i in range(1, m))
    p = float(np.clip(pi.sum() - np.triu(pij, 1).sum(), lower, upper))
    simple = (float(pi.max()), float(min(1.0, pi.sum())))
    return p, (float(lower), float(upper)), simple, corr, pij


def default_starts(dim: int, radius: float = 1.0) -> np.ndarray:
    """The origin and the 2 d points +-radius e_i: iHL-RF from each heads for the design point
    of the limit-state branch that dominates there."""
    eye = radius * np.eye(dim)
    return np.vstack([np.zeros(dim), eye, -eye])


def multi_start_form(
    limit_state: LimitState,
    dim: int,
    starts: np.ndarray | None = None,
    *,
    distinct_tol: float = 1e-3,
    **options,
) -> MultiFormResult:
    """iHL-RF (:func:`form_ihlrf`) from each start (default :func:`default_starts`); converged
    points closer than ``distinct_tol`` max(1, beta) are one design point. ``options`` go to
    :func:`form_ihlrf`."""
    starts = default_starts(dim) if starts is None else np.atleast_2d(starts)
    found: list[FormResult] = []
    failed, calls = [], 0
    for s in starts:
        s = np.asarray(s, dtype=np.float64)
        try:
            res = form_ihlrf(limit_state, dim, u0=None if not s.any() else s, **options)
        except ValueError as exc:
            failed.append(str(exc))
            continue
        calls += res.solver_calls
        if not res.converged:
            failed.append(res.message)
            continue
        if not any(
            np.linalg.norm(res.u_star - f.u_star) <= distinct_tol * max(1.0, abs(f.beta))
            for f in found
        ):
            found.append(res)
    found.sort(key=lambda f: -f.p)
    p, bounds, simple, corr, pij = series_bounds(found)
    return MultiFormResult(
        points=tuple(found),
        p=p,
        bounds=bounds,
        simple_bounds=simple,
        correlation=corr,
        pair_tails=pij,
        starts=len(starts),
        solver_calls=calls,
        failed_starts=tuple(failed),
    )
