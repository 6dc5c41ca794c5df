"""Shapley effects of dependent inputs (Owen 2014; Song, Nelson and Staum 2016).

The Shapley effect of input i shares Var f among the inputs by the Shapley value of the cost
c(J) = E[Var(f | X_-J)] (Song et al. 2016, which gives the same effects as Owen's
Var(E[f | X_J]) with a lower-variance estimator):

    Sh_i = sum over J not containing i of |J|! (d - |J| - 1)! / d! (c(J + i) - c(J)),

the effects sum to Var f, and they are defined (and >= 0) for dependent inputs, where Sobol's
decomposition is not unique. ``shapley_effects`` reports eta_i = Sh_i / Var f.

Estimator (Song et al. 2016, algorithm "random permutations"): for each of M random
permutations pi, for j = 1..d-1 and J = {pi_1..pi_j}, c(J) is estimated by N_o outer draws of
x_-J from its marginal and, for each, the sample variance of f over N_i draws of x_J from the
exact conditional X_J | X_-J = x_-J; the increments c(J_j) - c(J_{j-1}) are credited to pi_j,
and the last input gets V - c(J_{d-1}) with V the sample variance of f over N_v independent
draws. N_o = 1 and N_i = 3 are the authors' recommended choice. Cost: N_v + M (d - 1) N_o N_i.

Conditional sampling: the inputs are a Gaussian copula of correlation R (a study's
``correlation``; independence is R = I), so in normal scores z = Phi^-1(F(x)) ~ N(0, R) the
conditional law is Gaussian and exact:
z_J | z_-J ~ N(R_J,-J R_-J,-J^-1 z_-J, R_JJ - R_J,-J R_-J,-J^-1 R_-J,J), and x = F^-1(Phi(z)).

Confidence intervals (Iooss and Prieur 2019, sec. 4): the permutations are independent, so the
per-permutation credits of input i are iid and Sh_i's standard error is their standard
deviation / sqrt(M); V's is sqrt((m_4 - V^2) / N_v) from the N_v draws; the delta method gives
eta_i's. A permutation with a failed design (a non-finite output) is dropped whole (its credits
are not defined), as are failed variance draws; both are counted.

Split as SALib does: :func:`shapley_design` draws the points, the caller evaluates them in one
batch (a study's: :func:`jaxvib.analysis.shapley.study_shapley`), :func:`shapley_effects` is a
pure function of the design and the outputs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import combinations
from math import factorial

import numpy as np
from scipy import stats

from jaxvib.estimators.tables import ends, per_input_frame

DEFAULT_CONFIDENCE = 0.95


@dataclass(frozen=True)
class ShapleyDesign:
    """The points to evaluate and how they are laid out.

    ``points`` (N_v + M (d - 1) N_o N_i, d): first the N_v variance draws, then per
    permutation m, per position j = 1..d-1, per outer draw, its N_i inner draws.
    """

    names: tuple[str, ...]
    points: np.ndarray
    permutations: np.ndarray  # (M, d)
    n_var: int
    n_outer: int
    n_inner: int

    @property
    def n_evaluations(self) -> int:
        return int(self.points.shape[0])


@dataclass(frozen=True)
class ShapleyResult:
    """Normalised Shapley effects eta_i = Sh_i / Var f (d,) with CIs and their provenance."""

    names: tuple[str, ...]
    effects: np.ndarray  # (d,) eta_i; they sum to 1
    se: np.ndarray  # (d,) standard error of eta_i
    ci: np.ndarray  # (d, 2)
    shapley: np.ndarray  # (d,) Sh_i in output units squared
    variance: float
    variance_se: float
    n_permutations: int
    n_permutations_dropped: int
    n_var: int
    n_var_dropped: int
    n_outer: int
    n_inner: int
    n_evaluations: int
    confidence: float

    def to_frame(self):
        """One row per input: eta with its standard error and interval, Sh in units^2."""
        columns = {"shapley": self.effects, "se": self.se, **ends(self.ci)}
        return per_input_frame(self.names, {**columns, "shapley_unnormalised": self.shapley})

    @property
    def max_halfwidth(self) -> float:
        return float(np.max(np.diff(self.ci, axis=1)) / 2.0)


def conditional_normal(r: np.ndarray, given: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """(A, L) with z_J | z_given = A z_given + L e, e ~ N(0, I), for z ~ N(0, R) and J the
    complement of ``given`` (in increasing order): A = R_Jg R_gg^-1 and L the Cholesky factor
    of the Schur complement R_JJ - A R_gJ."""
    d = r.shape[0]
    g = np.asarray(sorted(given), dtype=int)
    j = np.setdiff1d(np.arange(d), g)
    if g.size == 0:
        return np.zeros((j.size, 0)), np.linalg.cholesky(r)
    a = np.linalg.solve(r[np.ix_(g, g)], r[np.ix_(g, j)]).T
    schur = r[np.ix_(j, j)] - a @ r[np.ix_(g, j)]
    return a, np.linalg.cholesky(0.5 * (schur + schur.T))


def shapley_design(
    x_of_z: Callable[[np.ndarray], np.ndarray],
    correlation: np.ndarray | None,
    *,
    names: Sequence[str],
    n_permutations: int,
    n_var: int,
    n_outer: int = 1,
    n_inner: int = 3,
    seed: int = 0,
) -> ShapleyDesign:
    """The points of the random-permutation estimator for a Gaussian copula.

    ``x_of_z`` maps normal scores z (n, d) to inputs (each column its F^-1(Phi(z))); the
    copula's correlation is ``correlation`` (None: independent). Deterministic for ``seed``.
    """
    d = len(names)
    r = np.eye(d) if correlation is None else np.asarray(correlation, dtype=np.float64)
    if r.shape != (d, d):
        raise ValueError(f"correlation has shape {r.shape}; {d} inputs need ({d}, {d})")
    for label, value, low in (
        ("n_permutations", n_permutations, 1),
        ("n_var", n_var, 2),
        ("n_outer", n_outer, 1),
        ("n_inner", n_inner, 2),
    ):
        if int(value) != value or value < low:
            raise ValueError(f"{label} must be an integer >= {low}; got {value!r}")
    if d < 2:
        raise ValueError(f"Shapley effects need at least 2 inputs; got {d}")
    try:
        chol = np.linalg.cholesky(r)
    except np.linalg.LinAlgError:
        raise ValueError("correlation matrix is not positive definite") from None
    rng = np.random.default_rng(seed)
    blocks = [rng.standard_normal((n_var, d)) @ chol.T]
    perms = np.array([rng.permutation(d) for _ in range(n_permutations)], dtype=int)
    cache: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}
    for perm in perms:
        for j in range(1, d):
            free = np.sort(perm[:j])  # J: drawn from the conditional
            given = tuple(int(k) for k in np.sort(perm[j:]))  # -J: the outer draw
            if given not in cache:
                cache[given] = conditional_normal(r, given)
            a, lc = cache[given]
            outer = rng.standard_normal((n_outer, d)) @ chol.T
            z = np.repeat(outer, n_inner, axis=0)
            e = rng.standard_normal((n_outer * n_inner, free.size))
            z[:, free] = z[:, list(given)] @ a.T + e @ lc.T
            blocks.append(z)
    z = np.concatenate(blocks)
    return ShapleyDesign(
        names=tuple(names),
        points=np.asarray(x_of_z(z), dtype=np.float64),
        permutations=perms,
        n_var=int(n_var),
        n_outer=int(n_outer),
        n_inner=int(n_inner),
    )


def shapley_effects(
    design: ShapleyDesign, y: np.ndarray, *, confidence: float = DEFAULT_CONFIDENCE
) -> ShapleyResult:
    """Normalised Shapley effects from the outputs ``y`` (n_evaluations,) at ``design``'s
    points (NaN for a failed design), with delta-method normal intervals at ``confidence``."""
    y = np.asarray(y, dtype=np.float64)
    if y.shape != (design.n_evaluations,):
        raise ValueError(f"expected {design.n_evaluations} outputs; got shape {y.shape}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    d, m = len(design.names), design.permutations.shape[0]
    yv = y[: design.n_var]
    yv = yv[np.isfinite(yv)]
    if yv.size < 2:
        raise ValueError(f"need at least 2 finite variance draws; got {yv.size}")
    var = float(np.var(yv, ddof=1))
    if not var > 0.0:
        raise ValueError("the output is constant over the variance draws (zero variance)")
    # (M, d - 1, N_o, N_i) inner samples -> conditional variances -> c(J_j) per position
    inner = y[design.n_var :].reshape(m, d - 1, design.n_outer, design.n_inner)
    c = np.var(inner, axis=3, ddof=1).mean(axis=2)  # (M, d - 1)
    keep = np.all(np.isfinite(c), axis=1)
    if np.count_nonzero(keep) < 2:
        raise ValueError(f"need at least 2 permutations without a failed design; got {keep.sum()}")
    c = c[keep]
    perms = design.permutations[keep]
    # credit of position j: c(J_j) - c(J_{j-1}), c(empty) = 0, c(all) = V
    steps = np.diff(np.column_stack([np.zeros(c.shape[0]), c, np.full(c.shape[0], var)]), axis=1)
    credits = np.zeros_like(steps)
    np.put_along_axis(credits, perms, steps, axis=1)  # credits[m, pi_j] = steps[m, j]
    # the last input's credit uses V, which is shared: its spread enters through var_se below
    sh = credits.mean(axis=0)
    sh_var = credits.var(axis=0, ddof=1) / credits.shape[0]
    centred = yv - yv.mean()
    var_se = float(np.sqrt(max(np.mean(centred**4) - var**2, 0.0) / yv.size))
    eta = sh / var
    se = np.sqrt(sh_var / var**2 + sh**2 * var_se**2 / var**4)
    z = stats.norm.ppf(0.5 + confidence / 2.0)
    return ShapleyResult(
        names=design.names,
        effects=eta,
        se=se,
        ci=np.column_stack([eta - z * se, eta + z * se]),
        shapley=sh,
        variance=var,
        variance_se=var_se,
        n_permutations=int(np.count_nonzero(keep)),
        n_permutations_dropped=int(m - np.count_nonzero(keep)),
        n_var=design.n_var,
        n_var_dropped=int(design.n_var - yv.size),
        n_outer=design.n_outer,
        n_inner=design.n_inner,
        n_evaluations=design.n_evaluations,
        confidence=float(confidence),
    )


def linear_gaussian_shapley(beta: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Exact normalised Shapley effects of f = beta^T x, x ~ N(mu, cov), by enumerating the
    subsets (Owen and Prieur 2017; Iooss and Prieur 2019, sec. 3): c(J) = E[Var(f | X_-J)] is
    the Gaussian conditional variance beta_J^T (cov_JJ - cov_J,-J cov_-J,-J^-1 cov_-J,J)
    beta_J. For testing the estimator; cost 2^d."""
    beta = np.asarray(beta, dtype=np.float64)
    cov = np.asarray(cov, dtype=np.float64)
    d = beta.size

    def cost(subset: tuple[int, ...]) -> float:
        j = list(subset)
        g = [k for k in range(d) if k not in subset]
        if not j:
            return 0.0
        s = cov[np.ix_(j, j)]
        if g:
            s = s - cov[np.ix_(j, g)] @ np.linalg.solve(cov[np.ix_(g, g)], cov[np.ix_(g, j)])
        return float(beta[j] @ s @ beta[j])

    sh = np.zeros(d)
    for i in range(d):
        others = [k for k in range(d) if k != i]
        for size in range(d):
            w = factorial(size) * factorial(d - size - 1) / factorial(d)
            for subset in combinations(others, size):
                sh[i] += w * (cost(tuple(sorted((*subset, i)))) - cost(subset))
    return sh / float(beta @ cov @ beta)
