"""Sensitivity indices from given data: the rows of any finished run, no new solves.

Pure numpy functions of a sample x (n, d) drawn from the input distribution and its outputs
y (n,), so any mc/lhs/sobol run serves (and inputs may be dependent: each index is a property
of the joint law, it needs no Saltelli design):

* first-order Sobol indices by partition (Plischke, Borgonovo and Smith 2013, sec. 3):
  the ranks of x_i cut into M equal-count classes and the between-class share
  S_raw = sum_m (n_m / n) (ybar_m - ybar)^2 / Var y (SALib's ``delta.analyze`` ``S1``, with its
  class count M(n)); S_raw is biased up by the noise of the class means, by (M - 1) / (n - M)
  of the within-class share in expectation, so the index reported is the ANOVA-corrected
  S_i = S_raw - (M - 1) / (n - M) (1 - S_raw) (epsilon-squared);
* Borgonovo's moment-independent delta, delta_i = 1/2 E_x_i int |f_y - f_{y|x_i}| dy, by the
  same partition with Gaussian kernel densities on a 100-point grid (Plischke et al. 2013,
  eq. 26) and their bootstrap bias reduction delta = 2 delta_hat - mean(delta_hat*) (eq. 30),
  delta_hat the plug-in value of the whole sample (equal to SALib's ``calc_delta`` on the same
  data). SALib 1.6's ``delta.analyze`` takes delta_hat on a bootstrap resample instead, so its
  ``delta_raw`` of a small delta sits higher (0.009-0.021 on the default study): not this;
* HSIC (Gretton et al. 2005; Da Veiga 2015) with Gaussian kernels of bandwidth the sample
  standard deviation of each variable: the unbiased U-statistic (Song et al. 2012) and the
  normalised R2-HSIC = HSIC(x_i, y) / sqrt(HSIC(x_i, x_i) HSIC(y, y)), with a permutation
  p-value for independence. Kernel matrices are n x n, so ``hsic_rows`` rows enter one test;
  ``hsic_subsets`` seeded subsets (disjoint where the rows suffice) each give R2-HSIC and a
  p-value: the R2-HSIC reported is their mean with the percentile interval over the subsets,
  and the verdict counts the subsets whose test rejects independence at 5 % (all: dependent;
  none: not shown; else unstable, use more rows), so no single subset decides it.

Confidence intervals: percentile intervals over row resamples of replicates whose resampling
bias is removed (S1: each replicate corrected once for the sample's noise and once for the
resample's; delta: the bias-reduced replicates 2 delta_hat - delta_hat*, the basic bootstrap).

The delta estimate of an input that does not act is biased up by the noise of the class
densities, the more the fewer rows a class holds: read it beside S1 and the HSIC test.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from jaxvib.estimators.tables import estimate, per_input_frame

DEFAULT_BOOT = 100
DEFAULT_CONFIDENCE = 0.95
DEFAULT_HSIC_ROWS = 1000
DEFAULT_HSIC_PERMUTATIONS = 100
DEFAULT_HSIC_SUBSETS = 5
HSIC_LEVEL = 0.05  # a subset's test rejects independence where its p-value is <= this
GRID_POINTS = 100  # the density grid of Plischke et al. 2013 (and SALib)
MAX_CLASSES = 48


def class_count(n: int) -> int:
    """Number of equal-count classes M for n rows (Plischke et al. 2013, as SALib uses):
    ceil(n^(2 / (7 + tanh((1500 - n) / 500)))), at most 48."""
    exponent = 2.0 / (7.0 + np.tanh((1500.0 - n) / 500.0))
    return int(np.round(min(int(np.ceil(n**exponent)), MAX_CLASSES)))


def _classes(x: np.ndarray, m: int) -> np.ndarray:
    """Class (0..m-1) of each row: its rank cut into m equal-count classes (SALib's rule)."""
    rank = stats.rankdata(x, method="ordinal")
    edges = np.linspace(0, x.size, m + 1)
    return np.clip(np.searchsorted(edges, rank, side="left") - 1, 0, m - 1)


def corrected_first_order(s_raw, n: int, m: int):
    """The between-class share less its expected noise, (M - 1) / (n - M) (1 - S_raw)."""
    return s_raw - (m - 1) / (n - m) * (1.0 - s_raw)


def first_order_partition(x: np.ndarray, y: np.ndarray, m: int) -> float:
    """Between-class variance share S_raw of y over m rank classes of x (SALib's)."""
    cls = _classes(x, m)
    count = np.bincount(cls, minlength=m)
    sums = np.bincount(cls, weights=y, minlength=m)
    used = count > 0
    means = sums[used] / count[used]
    return float(np.sum(count[used] * (means - y.mean()) ** 2) / y.size / np.var(y))


def _kde(y: np.ndarray, groups: np.ndarray, n_groups: int, grid: np.ndarray) -> np.ndarray:
    """Gaussian kernel density of each group of ``y`` on ``grid``, (n_groups, grid): scipy's
    ``gaussian_kde(bw_method="silverman")`` in one dimension (bandwidth (3 n / 4)^(-1/5) times
    the sample standard deviation), all groups in one pass; every group 0..n_groups-1 must
    hold at least 2 rows."""
    count = np.bincount(groups, minlength=n_groups).astype(np.float64)
    s1 = np.bincount(groups, weights=y, minlength=n_groups)
    s2 = np.bincount(groups, weights=y * y, minlength=n_groups)
    with np.errstate(invalid="ignore", divide="ignore"):
        sd = np.sqrt(np.maximum(s2 - s1 * s1 / count, 0.0) / (count - 1.0))
        bw = (0.75 * count) ** -0.2 * sd
    h = bw[groups][:, None]
    kern = np.exp(-0.5 * ((grid[None, :] - y[:, None]) / h) ** 2) / (np.sqrt(2.0 * np.pi) * h)
    order = np.argsort(groups, kind="stable")
    # every group holds a row (the caller's remap), so the start indices strictly increase
    starts = np.searchsorted(groups[order], np.arange(n_groups))
    sums = np.add.reduceat(kern[order], starts, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return sums / count[:, None]


def delta_partition(x: np.ndarray, y: np.ndarray, m: int, grid: np.ndarray) -> float:
    """Plischke et al. 2013 eq. 26: sum_m n_m / (2 n) int |f_y - f_y|m| dy on ``grid``.

    A class of fewer than 2 rows or of one repeated value has no density and is skipped (as
    SALib skips it)."""
    fy = _kde(y, np.zeros(y.size, dtype=int), 1, grid)[0]
    cls = _classes(x, m)
    count = np.bincount(cls, minlength=m)
    spread = np.bincount(cls, weights=(y - y.mean()) ** 2, minlength=m)  # 0: one value
    good = (count >= 2) & (spread > 0)
    rows = good[cls]
    if not np.any(rows):
        return 0.0
    remap = np.cumsum(good) - 1
    fc = _kde(y[rows], remap[cls[rows]], int(good.sum()), grid)
    dist = np.trapezoid(np.abs(fy[None, :] - fc), grid, axis=1)
    return float(np.sum(count[good] / (2.0 * y.size) * dist))


def _gauss_kernel(v: np.ndarray, bandwidth: float) -> np.ndarray:
    d = v[:, None] - v[None, :]
    return np.exp(-0.5 * (d / bandwidth) ** 2)


def _hsic_parts(k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K with zero diagonal, its row sums): what the U-statistic needs of a kernel matrix."""
    kt = k - np.diag(np.diag(k))
    return kt, kt.sum(axis=1)


def _hsic_from_parts(kt, k1, lt, l1) -> float:
    n = kt.shape[0]
    term = np.sum(kt * lt) + k1.sum() * l1.sum() / ((n - 1) * (n - 2)) - 2.0 / (n - 2) * (k1 @ l1)
    return float(term / (n * (n - 3)))


def hsic_u(k: np.ndarray, ell: np.ndarray) -> float:
    """Unbiased HSIC estimate (Song et al. 2012, eq. 5) from kernel matrices (n, n)."""
    n = k.shape[0]
    if n < 4:
        raise ValueError(f"the HSIC U-statistic needs at least 4 rows; got {n}")
    return _hsic_from_parts(*_hsic_parts(k), *_hsic_parts(ell))


def hsic(
    x: np.ndarray,
    y: np.ndarray,
    *,
    bandwidths: tuple[float, float] | None = None,
    n_permutations: int = 0,
    seed: int = 0,
) -> tuple[float, float, float]:
    """(HSIC, R2-HSIC, permutation p-value) of one input column x and the output y.

    Gaussian kernels of bandwidths (s_x, s_y), the sample standard deviations by default. The
    p-value is the share of ``n_permutations`` permutations of y (plus the data itself) whose
    HSIC is at least the data's (NaN with none)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    sx, sy = bandwidths if bandwidths is not None else (np.std(x), np.std(y))
    if not (sx > 0 and sy > 0):
        raise ValueError(f"HSIC needs non-constant variables; bandwidths {sx}, {sy}")
    if x.size < 4:
        raise ValueError(f"the HSIC U-statistic needs at least 4 rows; got {x.size}")
    kp = _hsic_parts(_gauss_kernel(x, sx))
    lp = _hsic_parts(_gauss_kernel(y, sy))
    h = _hsic_from_parts(*kp, *lp)
    r2 = h / np.sqrt(_hsic_from_parts(*kp, *kp) * _hsic_from_parts(*lp, *lp))
    p = float("nan")
    if n_permutations:
        rng = np.random.default_rng(seed)
        hits = 0
        for _ in range(n_permutations):
            perm = rng.permutation(y.size)
            hits += _hsic_from_parts(*kp, lp[0][perm][:, perm], lp[1][perm]) >= h
        p = (hits + 1) / (n_permutations + 1)
    return h, float(r2), p


@dataclass(frozen=True)
class GivenDataResult:
    """Given-data indices of d inputs (arrays (d,), intervals (d, 2))."""

    names: tuple[str, ...]
    s1: np.ndarray
    s1_ci: np.ndarray
    delta: np.ndarray
    delta_ci: np.ndarray
    hsic: np.ndarray
    r2_hsic: np.ndarray
    hsic_pvalue: np.ndarray
    n: int
    n_classes: int
    n_hsic_rows: int
    n_boot: int
    confidence: float
    variance: float
    hsic_permutations: int = 0  # the p-value's resolution is 1 / (hsic_permutations + 1)
    r2_hsic_ci: np.ndarray | None = None  # (d, 2) percentile interval over the subsets
    hsic_rejected: np.ndarray | None = None  # (d,) subsets whose test rejects at HSIC_LEVEL
    hsic_subsets: int = 1

    def hsic_verdicts(self) -> list[str]:
        """Per input: "dependent" (every subset's test rejects independence at 5 %), "not
        shown" (none does) or "unstable k/B" (the subsets disagree: use more rows)."""
        b = self.hsic_subsets
        if self.hsic_rejected is None or not self.hsic_permutations:
            return ["untested"] * len(self.names)
        return ["dependent" if k == b else "not shown" if k == 0 else f"unstable {k}/{b}"
                for k in self.hsic_rejected]  # fmt: skip

    def to_frame(self):
        """One row per input: S1, delta (with intervals), HSIC, R2-HSIC and its p-value."""
        return per_input_frame(
            self.names,
            {
                **estimate("S1", self.s1, self.s1_ci),
                **estimate("delta", self.delta, self.delta_ci),
                "hsic": self.hsic,
                **estimate("r2_hsic", self.r2_hsic, self._r2_ci),
                "hsic_pvalue": self.hsic_pvalue,
                "hsic_verdict": self.hsic_verdicts(),
            },
        )

    @property
    def _r2_ci(self) -> np.ndarray:
        nan = np.full((len(self.names), 2), np.nan)
        return self.r2_hsic_ci if self.r2_hsic_ci is not None else nan


def _check(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise ValueError(f"need x (n, d) and y (n,); got {x.shape} and {y.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("x and y must be finite (drop the failed rows first)")
    if x.shape[0] < 20:
        raise ValueError(f"given-data indices need at least 20 rows; got {x.shape[0]}")
    if not np.ptp(y) > 0:
        raise ValueError("the output is constant over the rows (zero variance)")
    return x, y


def _boot(n: int, n_boot: int, confidence: float, seed: int) -> tuple[np.ndarray, float]:
    if n_boot < 2:
        raise ValueError(f"n_boot must be >= 2; got {n_boot}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    return np.random.default_rng(seed).integers(0, n, size=(n_boot, n)), 50.0 * (1 - confidence)


def partition_first_order(
    x: np.ndarray,
    y: np.ndarray,
    *,
    n_boot: int = DEFAULT_BOOT,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Corrected first-order indices (d,) of each column of x (n, d) and their bootstrap
    percentile intervals (d, 2)."""
    x, y = _check(x, y)
    n, d = x.shape
    m = class_count(n)
    boots, tail = _boot(n, n_boot, confidence, seed)
    s1, ci = np.empty(d), np.empty((d, 2))
    for i in range(d):
        s1[i] = corrected_first_order(first_order_partition(x[:, i], y, m), n, m)
        rep = np.array([first_order_partition(x[b, i], y[b], m) for b in boots])
        # a resample's class means carry the sample's noise and their own, so S*_raw sits one
        # noise bias above S_raw, which sits one above S: corrected twice, the replicates
        # centre on the corrected S
        rep = corrected_first_order(corrected_first_order(rep, n, m), n, m)
        ci[i] = np.percentile(rep, [tail, 100.0 - tail])
    return s1, ci


def borgonovo_delta(
    x: np.ndarray,
    y: np.ndarray,
    *,
    n_boot: int = DEFAULT_BOOT,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Bias-reduced delta (d,) of each column of x (n, d) and basic-bootstrap intervals."""
    x, y = _check(x, y)
    n, d = x.shape
    m = class_count(n)
    grid = np.linspace(y.min(), y.max(), GRID_POINTS)
    boots, tail = _boot(n, n_boot, confidence, seed)
    delta, ci = np.empty(d), np.empty((d, 2))
    for i in range(d):
        d_hat = delta_partition(x[:, i], y, m, grid)
        rep = 2.0 * d_hat - np.array([delta_partition(x[b, i], y[b], m, grid) for b in boots])
        delta[i] = rep.mean()
        ci[i] = np.percentile(rep, [tail, 100.0 - tail])
    return delta, ci


def given_data_indices(
    x: np.ndarray,
    y: np.ndarray,
    *,
    names: Sequence[str] | None = None,
    n_boot: int = DEFAULT_BOOT,
    confidence: float = DEFAULT_CONFIDENCE,
    hsic_rows: int = DEFAULT_HSIC_ROWS,
    hsic_permutations: int = DEFAULT_HSIC_PERMUTATIONS,
    hsic_subsets: int = DEFAULT_HSIC_SUBSETS,
    seed: int = 0,
) -> GivenDataResult:
    """First-order indices, Borgonovo's delta and HSIC of each column of x (n, d) for y (n,).

    Rows with a non-finite entry must be removed by the caller (it knows why they failed).
    ``n_boot`` row bootstraps give the S1 and delta intervals (``n_boot >= 2``).
    """
    x, y = _check(x, y)
    n, d = x.shape
    names = tuple(names) if names is not None else tuple(f"x{i + 1}" for i in range(d))
    if len(names) != d:
        raise ValueError(f"{len(names)} names for {d} inputs")
    if hsic_rows < 4 or hsic_permutations < 0 or hsic_subsets < 1:
        raise ValueError(
            f"need hsic_rows >= 4, hsic_permutations >= 0 and hsic_subsets >= 1; got "
            f"{hsic_rows}, {hsic_permutations}, {hsic_subsets}"
        )
    kw = dict(n_boot=n_boot, confidence=confidence, seed=seed)
    s1, s1_ci = partition_first_order(x, y, **kw)
    delta, delta_ci = borgonovo_delta(x, y, **kw)
    subs = hsic_row_subsets(n, hsic_rows, hsic_subsets, seed + 1)
    h = np.array([[hsic(x[sub, i], y[sub], n_permutations=hsic_permutations,
                        seed=seed + i + 1000 * b) for b, sub in enumerate(subs)]
                  for i in range(d)])  # fmt: skip  # (d, B, 3)
    tail = 50.0 * (1 - confidence)
    return GivenDataResult(
        names=names,
        s1=s1,
        s1_ci=s1_ci,
        delta=delta,
        delta_ci=delta_ci,
        hsic=h[..., 0].mean(axis=1),
        r2_hsic=h[..., 1].mean(axis=1),
        hsic_pvalue=np.median(h[..., 2], axis=1),
        n=n,
        n_classes=class_count(n),
        n_hsic_rows=int(subs[0].size),
        n_boot=int(n_boot),
        confidence=float(confidence),
        variance=float(np.var(y)),
        hsic_permutations=int(hsic_permutations),
        r2_hsic_ci=np.percentile(h[..., 1], [tail, 100.0 - tail], axis=1).T,
        hsic_rejected=np.sum(h[..., 2] <= HSIC_LEVEL, axis=1),
        hsic_subsets=len(subs),
    )


def hsic_row_subsets(n: int, rows: int, count: int, seed: int) -> list[np.ndarray]:
    """``count`` sorted subsets of ``rows`` of n rows: consecutive blocks of one seeded
    permutation (disjoint) where n >= count rows, else each its own seeded draw; all n rows
    (one subset) where n <= rows."""
    if n <= rows:
        return [np.arange(n)]
    rng = np.random.default_rng(seed)
    if n >= count * rows:
        perm = rng.permutation(n)
        return [np.sort(perm[b * rows : (b + 1) * rows]) for b in range(count)]
    return [np.sort(rng.choice(n, rows, replace=False)) for _ in range(count)]
