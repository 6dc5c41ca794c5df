"""Non-parametric adaptive importance sampling (NAIS: Morio 2011, "Non-parametric adaptive
importance sampling for the probability estimation of a launcher impact position", Reliab.
Eng. Syst. Saf. 96; as in OpenTURNS' ``NAIS``) of P(g(U) <= 0), U ~ N(0, I), on a vectorised
limit state g(u) (n, d) -> (n,) (NaN: a failed solve).

Each level draws n points from the current proposal h (first N(0, I)), sets the level
gamma = max(0, rho quantile of g) and makes the next h the Gaussian kernel density of the
points with g <= gamma, weighted by phi(u) / h(u): a mixture with one component per point, so
every failure region the levels reach keeps its mass, with the bandwidth of Silverman's rule
for the weighted points (H = diag(s_j^2) (4 / ((d + 2) n_eff))^(2 / (d + 4)), s_j the weighted
standard deviation, n_eff Kish's effective size) times ``widen`` (default 2: the variances
doubled). Silverman's rule is tuned to estimate a density; an importance proposal must not be
lighter-tailed than its target, and on a curved limit state (the ridge b - u1 - 0.15 u2^2,
d = 6, P = 1e-4) Silverman's own bandwidth misses the failure set's far flanks: its interval
covered the exact P in 41 of 50 seeds (mean ratio 0.945), widened in 48 of 50 (0.991); the
two-region case 47-49 of 50 widened, 43-49 with Silverman's
(``experiments/reliability/TABLE.md``). Once gamma = 0 the last proposal draws ``n_final``
fresh points and only they estimate P = mean(1{g <= 0} phi / h): the plain importance-sampling
mean of an independent sample, its CI the normal interval of the weights' sample variance (so
the adaptation's randomness does not enter it).

A parametric Gaussian mixture fitted by weighted EM (cross-entropy, Kurtz and Song 2013) was
tried first and abandoned: with rho n = 100 points per level its components' covariances
collapse onto a few heavy weights (Kish size 6 of 100 at the second level on the two-region
test) and the estimate falls far below the truth, as Geyer, Papaioannou and Straub (2019,
Struct. Saf. 76) report for CE-GM.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import special

from jaxvib.estimators.reliability.regions import Region, failure_regions
from jaxvib.estimators.reliability.results import (
    RegionsOfHits,
    interval_columns,
    normal_ci,
    one_row_frame,
)

Values = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class KernelMixture:
    """Equal-bandwidth Gaussian mixture: weights (k,) summing to 1, centres (k, d) and the
    shared diagonal covariance ``bandwidth`` (d,) (variances)."""

    weights: np.ndarray
    centres: np.ndarray
    bandwidth: np.ndarray

    @classmethod
    def standard(cls, dim: int) -> KernelMixture:
        return cls(np.ones(1), np.zeros((1, dim)), np.ones(dim))

    def logpdf(self, u: np.ndarray) -> np.ndarray:
        u = np.atleast_2d(u)
        s = np.sqrt(self.bandwidth)
        z2 = (
            np.sum((u / s) ** 2, axis=1)[:, None]
            - 2.0 * (u / s) @ (self.centres / s).T
            + np.sum((self.centres / s) ** 2, axis=1)[None, :]
        )
        norm = -0.5 * (len(s) * np.log(2.0 * np.pi) + np.sum(np.log(self.bandwidth)))
        return special.logsumexp(-0.5 * np.maximum(z2, 0.0), b=self.weights, axis=1) + norm

    def sample(self, n: int, rng) -> np.ndarray:
        k = rng.choice(len(self.weights), size=n, p=self.weights)
        return self.centres[k] + np.sqrt(self.bandwidth) * rng.standard_normal(
            (n, self.centres.shape[1])
        )


WIDEN = 2.0  # the proposal's kernel variances over Silverman's (see the module doc)


def kernel_mixture(u: np.ndarray, w: np.ndarray, widen: float = 1.0) -> KernelMixture:
    """The weighted Gaussian kernel density of points u (n, d), Silverman's bandwidth (its
    variances) times ``widen``."""
    u = np.asarray(u, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    w = w / w.sum()
    n_eff = 1.0 / np.sum(w * w)
    d = u.shape[1]
    mean = w @ u
    var = w @ (u - mean) ** 2
    factor = (4.0 / ((d + 2.0) * n_eff)) ** (2.0 / (d + 4.0))
    return KernelMixture(w, u.copy(), np.maximum(var, 1e-12) * factor * widen)


@dataclass(frozen=True)
class NaisResult(RegionsOfHits):
    """P of the final importance sample, its standard error and normal CI, the levels gamma,
    the final proposal, the limit-state calls (adaptation and final sample) and the regions the
    final sample's failure points cover (weighted by their share of P)."""

    p: float
    se: float
    cov: float
    ci: tuple[float, float]
    confidence: float
    levels: tuple[float, ...]
    proposal: KernelMixture
    n_final: int
    n_hits: int
    ess: float  # Kish's effective sample size of the final failure weights
    solver_calls: int
    n_failed: int
    converged: bool
    regions: tuple[Region, ...]
    warnings: tuple[str, ...] = field(default=())
    method: str = "nais"

    def to_frame(self):
        return one_row_frame(
            {
                **interval_columns(self),
                "solver_calls": self.solver_calls,
                "n_failed": self.n_failed,
                "levels": len(self.levels),
                "ess": self.ess,
                "regions_found": self.regions_found,
                "converged": self.converged,
            }
        )


def nais(
    g: Values,
    dim: int,
    *,
    n: int = 1000,
    n_final: int = 2000,
    rho: float = 0.1,
    seed: int = 0,
    confidence: float = 0.95,
    max_levels: int = 30,
    widen: float = WIDEN,
) -> NaisResult:
    """P(g(U) <= 0) by NAIS (see the module doc): ``n`` points per adaptation level,
    ``n_final`` in the estimating sample, kernel variances ``widen`` x Silverman's."""
    if not 0.0 < rho < 0.5 or n * rho < 2 or n_final < 2 or not widen >= 1.0:
        raise ValueError(
            f"NAIS: need 0 < rho < 0.5, n * rho >= 2, n_final >= 2 and widen >= 1; got n={n}, "
            f"rho={rho}, n_final={n_final}, widen={widen}"
        )
    rng = np.random.default_rng(seed)
    run = _Adaptation(h=KernelMixture.standard(dim))
    for _ in range(max_levels):
        if _adapt(run, g, n, rho, widen, rng):
            break
    final = _final_sample(run, g, n_final, rng)
    return NaisResult(
        p=final.p,
        se=final.se,
        cov=final.se / final.p if final.p > 0 else float("nan"),
        ci=normal_ci(final.p, final.se, confidence),
        confidence=confidence,
        levels=tuple(run.levels),
        proposal=run.h,
        n_final=n_final,
        n_hits=int(final.hit.sum()),
        ess=final.ess,
        solver_calls=run.calls,
        n_failed=run.n_failed,
        converged=run.converged,
        regions=failure_regions(final.u[final.hit], final.weights, seed=seed),
        warnings=tuple(_warnings(run, final, n, rho, max_levels)),
    )


@dataclass
class _Adaptation:
    """The state of NAIS's levels: the current proposal h, the levels gamma so far, the calls
    and failed solves (the final sample's added too), and how the levels ended."""

    h: KernelMixture
    levels: list = field(default_factory=list)
    calls: int = 0
    n_failed: int = 0
    converged: bool = False
    gamma: float = np.inf
    stuck: bool = False


@dataclass(frozen=True)
class _Final:
    """The final importance sample: its points u, which hit the failure set, the weights
    phi / h of the hits, P and its standard error, and Kish's effective size of the hits."""

    u: np.ndarray
    hit: np.ndarray
    weights: np.ndarray
    p: float
    se: float
    ess: float


def _adapt(run: _Adaptation, g, n, rho, widen, rng) -> bool:
    """One level: n points of h, the level gamma and the next h from the points below it.
    True when the levels end (gamma reached 0, or too few points were solved)."""
    u = run.h.sample(n, rng)
    gv = np.asarray(g(u), dtype=np.float64)
    run.calls += n
    bad = ~np.isfinite(gv)
    run.n_failed += int(bad.sum())
    u, gv = u[~bad], gv[~bad]
    if gv.size < max(2, rho * n):  # too few solved points to set a level
        run.stuck = True
        return True
    run.gamma = max(0.0, float(np.quantile(gv, rho)))
    run.levels.append(run.gamma)
    elite = gv <= run.gamma
    logw = _log_phi(u[elite]) - run.h.logpdf(u[elite])
    run.h = kernel_mixture(u[elite], np.exp(logw - logw.max()), widen)
    if run.gamma == 0.0:
        run.converged = True
        return True
    return False


def _final_sample(run: _Adaptation, g, n_final, rng) -> _Final:
    """P = mean(1{g <= 0} phi / h) over the solved points of n_final fresh points of h."""
    u = run.h.sample(n_final, rng)
    gv = np.asarray(g(u), dtype=np.float64)
    run.calls += n_final
    ok = np.isfinite(gv)
    run.n_failed += int(np.count_nonzero(~ok))
    hit = ok & (gv <= 0.0)
    v = np.zeros(n_final)
    v[hit] = np.exp(_log_phi(u[hit]) - run.h.logpdf(u[hit]))
    wh = v[hit]
    return _Final(
        u=u,
        hit=hit,
        weights=wh,
        p=float(v[ok].mean()),
        se=float(v[ok].std(ddof=1) / np.sqrt(np.count_nonzero(ok))),
        ess=float(wh.sum() ** 2 / np.sum(wh**2)) if wh.size else 0.0,
    )


def _warnings(run: _Adaptation, final: _Final, n, rho, max_levels) -> list[str]:
    """Why the levels stopped short, and a final sample without hits or with degenerate
    weights."""
    warnings, wh, ess = [], final.weights, final.ess
    if run.stuck:
        warnings.append(f"stopped: fewer than {rho * n:.0f} of a level's {n} points were solved")
    elif not run.converged:
        warnings.append(
            f"the levels did not reach g = 0 in {max_levels} levels (last {run.gamma:g})"
        )
    if not wh.size:
        warnings.append("no failure point in the final sample: P = 0 is only a bound")
    if wh.size and ess < 0.1 * wh.size:
        warnings.append(
            f"the final weights are degenerate (effective sample size {ess:.0f} of {wh.size} "
            "hits): the standard error is unreliable"
        )
    return warnings


def _log_phi(u: np.ndarray) -> np.ndarray:
    u = np.atleast_2d(u)
    return -0.5 * np.sum(u * u, axis=1) - 0.5 * u.shape[1] * np.log(2.0 * np.pi)
