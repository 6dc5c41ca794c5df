"""Subset simulation (Au and Beck 2001) of P(g(U) <= 0), U ~ N(0, I), on a vectorised limit
state g(u) (n, d) -> (n,); NaN marks a point whose solve failed.

Level 0 is plain Monte Carlo with n points. At each level the p0 n points with the smallest g
seed n p0 Markov chains of length 1 / p0 whose states stay in the level {g <= b_j}; the chains
run side by side, so one level costs 1 / p0 - 1 vectorised calls of at most n p0 points. The
threshold b_j is the p0 quantile of the level's g; the last level (b_j <= 0) counts the
failures among its n points. Two chain kernels:

- ``"mma"``, the modified (component-wise) Metropolis algorithm of Au and Beck (2001, sec. 4):
  a candidate coordinate xi_k = u_k + w eps (eps ~ N(0, 1)) is kept with probability
  min(1, phi(xi_k) / phi(u_k)); the candidate replaces the state only if it stays in the level.
- ``"cs"`` (default), conditional sampling in standard-normal space (Papaioannou, Betz, Zwirglmaier
  and Straub 2015, "MCMC algorithms for subset simulation", Prob. Eng. Mech. 41): the candidate
  rho u + sqrt(1 - rho^2) eps leaves N(0, I) invariant, so it is kept whenever it stays in the
  level. Far out in the tails MMA's coordinate moves along the design point's direction are
  nearly all refused by the prior ratio (at u_k = 4.75 a step of +0.5 is kept with
  probability 0.08), its chains stick, and the levels' estimates become correlated beyond
  what Au and Beck's c.o.v. counts: on g = beta - u_1 in 4 dimensions at P = 1e-6 with
  n = 1000 its 95 % interval covered the truth in 75 % of 200 seeds, conditional sampling
  (rho = 0.8) in 92 %.

The c.o.v. is Au and Beck's (2001, eqs. 26-29): level 0 (iid) delta_0^2 = (1 - p0) / (p0 n),
each conditional level delta_j^2 = (1 - p_j) / (p_j n) (1 + gamma_j) with gamma_j from the
correlation of the next-level indicator along the chains, and delta^2 = sum delta_j^2 (the
levels taken as uncorrelated, as Au and Beck recommend). The interval is log-normal, P
exp(-+ z delta): P is a product of level estimates. The levels are not uncorrelated (the seeds
of a level are states of the previous level's chains), so this delta understates the error
somewhat: on two separated regions in 4 dimensions (n = 1000) the interval covered the truth
in 94, 93 and 89 % of 200 seeds at P = 1e-2, 1e-4, 1e-6. ``cov_bound`` is Au and Beck's bound
for fully correlated levels, sum delta_j, and ``ci_bound`` its interval: never too narrow
there, and much wider (a factor 50 between its ends at 1e-6).

Failed points (NaN) count as not in the level: a chain's candidate whose solve fails is
rejected; level 0 keeps them out of the seeds; both are counted.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from jaxvib.estimators.reliability.regions import Region, failure_regions, lognormal_ci
from jaxvib.estimators.reliability.results import RegionsOfHits, interval_columns, one_row_frame

Values = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SubsetResult(RegionsOfHits):
    """P, its Au-Beck c.o.v. and log-normal CI, the levels' thresholds and acceptance rates,
    the limit-state calls and the failure regions the last level's failure points cover."""

    p: float
    cov: float
    ci: tuple[float, float]
    cov_bound: float
    ci_bound: tuple[float, float]
    confidence: float
    levels: tuple[float, ...]  # the intermediate thresholds b_1, ..., then 0
    level_cov: tuple[float, ...]  # delta_j of each level
    acceptance: tuple[float, ...]  # the Metropolis acceptance rate of each conditional level
    n_per_level: int
    p0: float
    solver_calls: int
    n_failed: int
    converged: bool
    regions: tuple[Region, ...]
    warnings: tuple[str, ...] = field(default=())
    sampler: str = "cs"
    method: str = "subset"

    def to_frame(self):
        return one_row_frame(
            {
                **interval_columns(self),
                "ci_bound_lo": self.ci_bound[0],
                "ci_bound_hi": self.ci_bound[1],
                "solver_calls": self.solver_calls,
                "n_failed": self.n_failed,
                "levels": len(self.levels),
                "regions_found": self.regions_found,
                "converged": self.converged,
            }
        )


def _gamma(indicator: np.ndarray) -> float:
    """Au and Beck's gamma_j from (n_chains, length) indicators of the next level."""
    nc, ns = indicator.shape
    p = indicator.mean()
    r0 = p * (1.0 - p)
    if r0 <= 0.0:
        return 0.0
    gamma = 0.0
    for k in range(1, ns):
        rk = np.sum(indicator[:, : ns - k] * indicator[:, k:]) / (nc * (ns - k)) - p * p
        gamma += 2.0 * (1.0 - k / ns) * rk / r0
    return max(gamma, 0.0)


def subset_simulation(
    g: Values,
    dim: int,
    *,
    n: int = 1000,
    p0: float = 0.1,
    seed: int = 0,
    confidence: float = 0.95,
    sampler: str = "cs",
    width: float | None = None,
    max_levels: int = 20,
) -> SubsetResult:
    """P(g(U) <= 0) by subset simulation with ``n`` points per level (see the module doc).

    ``sampler``: ``"cs"`` or ``"mma"``. ``width``: the proposal's standard deviation per
    coordinate, sqrt(1 - rho^2) for ``cs`` (default 0.6, rho = 0.8), w for ``mma`` (default 1,
    Au and Beck's: the spread of the prior). Stops unconverged after ``max_levels`` (P <
    p0^max_levels is then only bounded).
    """
    width, n_chains, length = _check_options(n, p0, sampler, width)
    rng = np.random.default_rng(seed)
    run = _level_zero(g, n, dim, rng)
    for _ in range(max_levels):
        if _next_level(run, g, n_chains, length, p0, KERNELS[sampler], width, rng):
            break
    return _result(run, n_chains, max_levels, confidence, seed, p0, sampler)


@dataclass
class _Levels:
    """The state of subset simulation between levels: the current level's points ``u`` and
    their g (inf where a solve failed), what the levels so far found, and the counts."""

    u: np.ndarray
    gv: np.ndarray
    calls: int
    n_failed: int
    levels: list = field(default_factory=list)  # thresholds b_j, then 0
    covs: list = field(default_factory=list)  # delta_j
    acc: list = field(default_factory=list)  # acceptance rates
    p: float = 1.0
    converged: bool = False
    stuck: bool = False
    chains: int | None = None  # the number of chains the level's points come from (None: iid)

    @property
    def n(self) -> int:
        """Points per level."""
        return self.gv.size


def _check_options(n, p0, sampler, width):
    """The proposal width (its default for ``sampler``), the number of chains and their
    length; a ValueError for a sampler, width, n or p0 out of range."""
    if sampler not in KERNELS:
        raise ValueError(
            f"subset simulation: sampler must be one of {sorted(KERNELS)}; got {sampler!r}"
        )
    width = DEFAULT_WIDTH[sampler] if width is None else float(width)
    if not 0.0 < width <= (1.0 if sampler == "cs" else np.inf):
        raise ValueError(f"subset simulation: width {width} out of range for {sampler!r}")
    n_chains = int(round(n * p0))
    length = n // max(n_chains, 1)
    if not 0.0 < p0 < 0.5 or n_chains < 2 or n_chains * length != n:
        raise ValueError(
            f"subset simulation: need 0 < p0 < 0.5 and n * p0 an integer >= 2 dividing n; "
            f"got n={n}, p0={p0}"
        )
    return width, n_chains, length


def _level_zero(g, n, dim, rng) -> _Levels:
    """Level 0: plain Monte Carlo with n points, failed solves set to g = inf."""
    u = rng.standard_normal((n, dim))
    gv = np.asarray(g(u), dtype=np.float64)
    failed = ~np.isfinite(gv)
    return _Levels(u=u, gv=np.where(failed, np.inf, gv), calls=n, n_failed=int(failed.sum()))


def _next_level(run: _Levels, g, n_chains, length, p0, kernel, width, rng) -> bool:
    """One level: its threshold, its delta_j and (unless it is the last) the chains that fill
    the next one. True when the levels end (converged, or stuck on unsolved points)."""
    n = run.n
    order = np.argsort(run.gv, kind="stable")
    b = float(run.gv[order[n_chains - 1]])
    if not np.isfinite(b):  # fewer than n p0 points of the level could be solved
        run.stuck = True
        return True
    if b <= 0.0:
        hits = run.gv <= 0.0
        p_last = float(hits.mean())
        run.levels.append(0.0)
        run.converged = True
        run.covs.append(_level_cov(p_last, n, hits, run.chains))
        run.p *= p_last
        return True
    run.covs.append(_level_cov(p0, n, run.gv <= b, run.chains))
    run.levels.append(b)
    run.p *= p0
    seeds = order[:n_chains]
    run.u, run.gv, rate, used, bad = kernel(g, run.u[seeds], run.gv[seeds], b, length, width, rng)
    run.calls += used
    run.n_failed += bad
    run.acc.append(rate)
    run.chains = n_chains
    return False


def _warnings(run: _Levels, n_chains, max_levels) -> list[str]:
    """Why P is unknown or only bounded, and chains that barely move."""
    warnings = []
    if run.stuck:
        warnings.append(f"stopped: fewer than {n_chains} of a level's {run.n} points were solved")
    elif not run.converged:
        warnings.append(
            f"not converged in {max_levels} levels: P < {run.p:.1e} (last threshold "
            f"{run.levels[-1]:g})"
        )
    if run.acc and min(run.acc) < 0.1:
        warnings.append(
            f"Metropolis acceptance down to {min(run.acc):.2f}: the chains barely move, the "
            "c.o.v. understates the error; lower the proposal width"
        )
    return warnings


def _result(run: _Levels, n_chains, max_levels, confidence, seed, p0, sampler) -> SubsetResult:
    """The result of the levels: P with its c.o.v. and intervals where they converged."""
    p, covs, converged = run.p, run.covs, run.converged
    cov = float(np.sqrt(float(np.sum(np.square(covs))))) if p > 0 else float("nan")
    bound = float(np.sum(covs)) if p > 0 else float("nan")
    hits = run.gv <= 0.0
    regions = failure_regions(run.u[hits], seed=seed) if converged else ()
    # unconverged after max_levels, P is below the product so far; stuck, nothing is known
    unknown = (float("nan"), float("nan")) if run.stuck else (0.0, float(p))
    return SubsetResult(
        p=float(p) if converged else float("nan"),
        cov=cov if converged else float("nan"),
        ci=lognormal_ci(p, cov, confidence) if converged else unknown,
        cov_bound=bound if converged else float("nan"),
        ci_bound=lognormal_ci(p, bound, confidence) if converged else unknown,
        confidence=confidence,
        levels=tuple(run.levels),
        level_cov=tuple(map(float, covs)),
        acceptance=tuple(run.acc),
        n_per_level=run.n,
        p0=p0,
        solver_calls=run.calls,
        n_failed=run.n_failed,
        converged=bool(converged),
        regions=regions,
        warnings=tuple(_warnings(run, n_chains, max_levels)),
        sampler=sampler,
    )


def _level_cov(p_j, n, indicator, chains) -> float:
    """delta_j of one level: iid at level 0 (chains None), else with Au-Beck's gamma_j; the
    level's points are stored chain by chain (``chains`` rows of length 1/p0)."""
    if p_j <= 0.0:
        return float("inf")
    base = (1.0 - p_j) / (p_j * n)
    if chains is None:
        return float(np.sqrt(base))
    return float(np.sqrt(base * (1.0 + _gamma(indicator.reshape(chains, -1)))))


def _mma(g, u0, g0, b, length, width, rng):
    """n_chains modified-Metropolis chains of ``length`` states from the seeds u0 in
    {g <= b}; the states come back chain by chain (row c * length + l), with the acceptance
    rate, the calls and how many candidates failed to solve."""

    def step(cur, gcur):
        xi = cur + width * rng.standard_normal(cur.shape)
        keep = np.log(rng.random(cur.shape)) < 0.5 * (cur * cur - xi * xi)
        cand = np.where(keep, xi, cur)
        moved = np.any(keep, axis=1)
        gc, calls, bad = gcur.copy(), 0, 0
        if np.any(moved):
            val = np.asarray(g(cand[moved]), dtype=np.float64)
            calls = int(moved.sum())
            bad = int(np.count_nonzero(~np.isfinite(val)))
            gc[moved] = np.where(np.isfinite(val), val, np.inf)
        return cand, gc, moved & (gc <= b), calls, bad

    return _chains(u0, g0, length, step)


def _cs(g, u0, g0, b, length, width, rng):
    """n_chains conditional-sampling chains (as :func:`_mma` returns them)."""
    rho = np.sqrt(1.0 - width * width)

    def step(cur, gcur):
        cand = rho * cur + width * rng.standard_normal(cur.shape)
        val = np.asarray(g(cand), dtype=np.float64)
        bad = int(np.count_nonzero(~np.isfinite(val)))
        return cand, val, np.isfinite(val) & (val <= b), len(cur), bad

    return _chains(u0, g0, length, step)


def _chains(u0, g0, length, step):
    """Chains of ``length`` states from the seeds u0 (their g0), side by side: ``step(cur,
    gcur) -> (candidates, their g, taken, calls, failed solves)`` proposes one move of every
    chain; a taken candidate replaces the state. Returns the states chain by chain, their g,
    the acceptance rate, the calls and the failed solves."""
    nc, dim = u0.shape
    states = np.empty((nc, length, dim))
    values = np.empty((nc, length))
    states[:, 0], values[:, 0] = u0, g0
    cur, gcur = u0.copy(), g0.copy()
    accepted, calls, bad = 0, 0, 0
    for i in range(1, length):
        cand, gc, take, used, failed = step(cur, gcur)
        calls += used
        bad += failed
        cur = np.where(take[:, None], cand, cur)
        gcur = np.where(take, gc, gcur)
        accepted += int(take.sum())
        states[:, i], values[:, i] = cur, gcur
    rate = accepted / (nc * (length - 1)) if length > 1 else 1.0
    return states.reshape(-1, dim), values.reshape(-1), rate, calls, bad


KERNELS = {"cs": _cs, "mma": _mma}
DEFAULT_WIDTH = {"cs": 0.6, "mma": 1.0}
