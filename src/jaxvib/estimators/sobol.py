"""Variance-based (Sobol) sensitivity indices from a Saltelli design: pure numpy functions of
arrays (design, estimators, row bootstrap), no model.

Design (Saltelli et al. 2010, sec. 3): draw N points of a 2d-dimensional unit sample; A is the
first d columns, B the last d, and AB_i is A with its column i taken from B. The model is run on
A, B and the d matrices AB_i: N (d + 2) evaluations.

Estimators, with f centred by the mean of all N (d + 2) evaluations (as SALib does; the indices
are shift-invariant in expectation and centring lowers the variance of the first-order one) and
V = Var(f_A ++ f_B) (population variance of the 2N values):

    S_i  = mean(f_B (f_ABi - f_A)) / V         first order, Saltelli et al. 2010, table 2 (b)
    ST_i = mean((f_A - f_ABi)^2) / (2 V)       total order, Jansen 1999 (table 2 (f))
    S_ij = mean(f_BAi f_ABj - f_A f_B) / V - S_i - S_j      second order, Saltelli 2002

Second order (Saltelli 2002, as SALib's ``calc_second_order=True``) also needs BA_i, B with its
column i from A: N (2d + 2) evaluations, and the centring mean then runs over all of them, so
every point estimate equals SALib's on the same samples.

Confidence intervals: percentile intervals over bootstrap resamples of the N base rows (a row:
f_A, f_B, f_AB1..f_ABd of one base point); every estimator is a function of row means, so all
resamples are one matrix product of multinomial counts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from jaxvib.estimators.tables import estimate, per_input_frame

DEFAULT_BOOTSTRAP = 1000
DEFAULT_CONFIDENCE = 0.95


def saltelli_design(
    unit: np.ndarray, ppfs: Sequence[Callable[[np.ndarray], np.ndarray]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A (N, d), B (N, d) and AB (d, N, d) in input units from unit points (N, 2d).

    ``ppfs[i]`` maps u in (0, 1) to input i's values (its inverse CDF). ``AB[i]`` is A with
    column i from B.
    """
    unit = np.asarray(unit, dtype=np.float64)
    d = len(ppfs)
    if unit.ndim != 2 or unit.shape[1] != 2 * d:
        raise ValueError(f"unit sample must have shape (N, {2 * d}); got {unit.shape}")
    x = np.column_stack([ppfs[i % d](unit[:, i]) for i in range(2 * d)])
    a, b = x[:, :d], x[:, d:]
    ab = np.repeat(a[None], d, axis=0)
    for i in range(d):
        ab[i, :, i] = b[:, i]
    return a, b, ab


def ba_design(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """BA (d, N, d) for second-order indices: ``BA[i]`` is B with column i from A."""
    d = a.shape[1]
    ba = np.repeat(np.asarray(b)[None], d, axis=0)
    for i in range(d):
        ba[i, :, i] = a[:, i]
    return ba


def stack_design(
    a: np.ndarray, b: np.ndarray, ab: np.ndarray, ba: np.ndarray | None = None
) -> np.ndarray:
    """All evaluation points as one (N (d + 2), d) array in the order A, B, AB_1, ..., AB_d
    (then BA_1, ..., BA_d when ``ba`` is given: N (2d + 2) rows)."""
    return np.concatenate([a, b, *ab, *(ba if ba is not None else ())], axis=0)


def split_outputs(y: np.ndarray, n: int, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of `stack_design` for outputs: f_A (N,), f_B (N,), f_AB (N, d)."""
    y = np.asarray(y, dtype=np.float64)
    if y.shape != (n * (d + 2),):
        raise ValueError(f"expected {n * (d + 2)} outputs for N={n}, d={d}; got {y.shape}")
    return y[:n], y[n : 2 * n], y[2 * n :].reshape(d, n).T


def split_outputs_second_order(
    y: np.ndarray, n: int, d: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of `stack_design` with ``ba``: f_A (N,), f_B (N,), f_AB (N, d), f_BA (N, d)."""
    y = np.asarray(y, dtype=np.float64)
    if y.shape != (n * (2 * d + 2),):
        raise ValueError(f"expected {n * (2 * d + 2)} outputs for N={n}, d={d}; got {y.shape}")
    fab = y[2 * n : (d + 2) * n].reshape(d, n).T
    return y[:n], y[n : 2 * n], fab, y[(d + 2) * n :].reshape(d, n).T


def _pairs(d: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j), i < j, in row-major order."""
    return np.triu_indices(d, k=1)


def _row_table(
    fa: np.ndarray, fb: np.ndarray, fab: np.ndarray, fba: np.ndarray | None = None
) -> np.ndarray:
    """Per-row quantities whose means determine every estimator, shape (N, 4 + 4d), with
    ``fba`` (N, 5 + 5d + d (d - 1) / 2).

    Columns: a, b, a^2, b^2, then per input i: ab_i, b (ab_i - a), ab_i - a, (a - ab_i)^2;
    with ``fba`` then a b, per input ba_i, and per pair i < j ba_i ab_j.
    Values are pre-shifted by the overall mean so the moments are well conditioned.
    """
    every = [fa, fb, fab.ravel(), *(() if fba is None else (fba.ravel(),))]
    c0 = np.mean(np.concatenate(every))
    a, b, ab = fa - c0, fb - c0, fab - c0
    diff = ab - a[:, None]
    cols = [a, b, a * a, b * b, ab, b[:, None] * diff, diff, diff * diff]
    if fba is not None:
        ba = fba - c0
        i, j = _pairs(fab.shape[1])
        cols += [a * b, ba, ba[:, i] * ab[:, j]]
    return np.column_stack(cols)


def _indices_from_means(
    m: np.ndarray, d: int, second_order: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """(S1, ST, V, S2 or None) from row means ``m`` (..., k) of `_row_table`; S2 is
    (..., d (d - 1) / 2) over the pairs of `_pairs`."""
    ma, mb, ma2, mb2 = m[..., 0], m[..., 1], m[..., 2], m[..., 3]
    mab = m[..., 4 : 4 + d]
    mbdiff = m[..., 4 + d : 4 + 2 * d]
    mdiff = m[..., 4 + 2 * d : 4 + 3 * d]
    mdiff2 = m[..., 4 + 3 * d : 4 + 4 * d]
    var = 0.5 * (ma2 + mb2) - (0.5 * (ma + mb)) ** 2
    if not second_order:
        centre = (ma + mb + mab.sum(axis=-1)) / (d + 2)
    else:
        mba = m[..., 5 + 4 * d : 5 + 5 * d]
        centre = (ma + mb + mab.sum(axis=-1) + mba.sum(axis=-1)) / (2 * d + 2)
    c = centre[..., None]
    s1 = (mbdiff - c * mdiff) / var[..., None]
    st = 0.5 * mdiff2 / var[..., None]
    if not second_order:
        return s1, st, var, None
    i, j = _pairs(d)
    mab_b = m[..., 4 + 4 * d]
    mbaab = m[..., 5 + 5 * d :]
    # mean((ba_i - c)(ab_j - c) - (a - c)(b - c)): the c^2 terms cancel
    vij = mbaab - c * (mba[..., i] + mab[..., j]) - (mab_b - centre * (ma + mb))[..., None]
    s2 = vij / var[..., None] - s1[..., i] - s1[..., j]
    return s1, st, var, s2


def bootstrap_row_means(
    table: np.ndarray, n_boot: int, *, seed: int, max_cells: int = 4_000_000
) -> np.ndarray:
    """Means of ``table`` (N, k) over ``n_boot`` resamples of its rows with replacement.

    Each resample is a multinomial count vector over the N rows: the means are ``counts @
    table / N``, in blocks of at most ``max_cells`` counts; (n_boot, k), seeded.
    """
    table = np.asarray(table, dtype=np.float64)
    n = table.shape[0]
    rng = np.random.default_rng(seed)
    per_block = max(1, max_cells // max(n, 1))
    out = np.empty((n_boot, table.shape[1]))
    for lo in range(0, n_boot, per_block):
        hi = min(n_boot, lo + per_block)
        counts = rng.multinomial(n, np.full(n, 1.0 / n), size=hi - lo).astype(np.float64)
        out[lo:hi] = counts @ table / n
    return out


def percentile_ci(samples: np.ndarray, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    """Equal-tailed percentile interval over axis 0 of bootstrap replicates."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    tail = 50.0 * (1.0 - confidence)
    lo, hi = np.percentile(samples, [tail, 100.0 - tail], axis=0)
    return lo, hi


@dataclass(frozen=True)
class SobolResult:
    """First- and total-order indices of d inputs with bootstrap percentile intervals.

    Arrays have shape (d,). ``variance`` is V = Var(f_A ++ f_B) in output units squared;
    ``n`` the number of base rows used (rows with a non-finite output dropped: ``n_dropped``).
    """

    names: tuple[str, ...]
    s1: np.ndarray
    s1_ci: np.ndarray  # (d, 2)
    st: np.ndarray
    st_ci: np.ndarray  # (d, 2)
    variance: float
    mean: float
    n: int
    n_dropped: int
    n_boot: int
    confidence: float
    # second order (Saltelli 2002) when the design had BA_i: (d, d), S2[i, j] for i < j and
    # NaN elsewhere; the CI (d, d, 2)
    s2: np.ndarray | None = None
    s2_ci: np.ndarray | None = None

    @property
    def max_halfwidth(self) -> float:
        """Largest CI half-width over every S1 and ST interval (the growth target's measure;
        S2 intervals are reported, not targeted)."""
        widths = np.concatenate([np.diff(self.s1_ci, axis=1), np.diff(self.st_ci, axis=1)])
        return float(np.max(widths) / 2.0)

    def to_frame(self):
        """One row per input: S1 and ST with their interval ends (pandas DataFrame)."""
        columns = {**estimate("S1", self.s1, self.s1_ci), **estimate("ST", self.st, self.st_ci)}
        return per_input_frame(self.names, columns, index=True)

    def s2_rows(self) -> list[dict]:
        """One row per pair i < j: S2 with its interval ([] without second order)."""
        if self.s2 is None:
            return []
        names, (i, j) = self.names, _pairs(len(self.names))
        return [
            {"parameter_i": names[a], "parameter_j": names[b], "S2": float(self.s2[a, b]),
             "S2_lo": float(self.s2_ci[a, b, 0]), "S2_hi": float(self.s2_ci[a, b, 1])}
            for a, b in zip(i, j, strict=True)
        ]  # fmt: skip


def finite_rows(fa: np.ndarray, fb: np.ndarray, fab: np.ndarray) -> np.ndarray:
    """Mask (N,) of base rows whose N (d + 2) outputs are all finite."""
    return np.isfinite(fa) & np.isfinite(fb) & np.all(np.isfinite(fab), axis=1)


def sobol_indices(
    fa: np.ndarray,
    fb: np.ndarray,
    fab: np.ndarray,
    fba: np.ndarray | None = None,
    *,
    names: Sequence[str] | None = None,
    n_boot: int = DEFAULT_BOOTSTRAP,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> SobolResult:
    """Saltelli 2010 first-order and Jansen total-order indices with bootstrap CIs.

    ``fa``, ``fb``: model outputs (N,) on A and B; ``fab``: (N, d), column i on AB_i; ``fba``
    (N, d), column i on BA_i, adds the second-order indices (Saltelli 2002). A base row with
    any non-finite output (a failed design) is dropped whole; the count is reported.
    ``n_boot`` resamples of the rows give percentile intervals at ``confidence``.
    """
    fa, fb, fab = (np.asarray(v, dtype=np.float64) for v in (fa, fb, fab))
    if fab.ndim != 2 or fa.shape != fb.shape or fab.shape[0] != fa.shape[0]:
        raise ValueError(
            f"need fa (N,), fb (N,), fab (N, d); got {fa.shape}, {fb.shape}, {fab.shape}"
        )
    second = fba is not None
    if second:
        fba = np.asarray(fba, dtype=np.float64)
        if fba.shape != fab.shape:
            raise ValueError(f"need fba of fab's shape {fab.shape}; got {fba.shape}")
    d = fab.shape[1]
    names = tuple(names) if names is not None else tuple(f"x{i + 1}" for i in range(d))
    if len(names) != d:
        raise ValueError(f"{len(names)} names for {d} inputs")
    keep = finite_rows(fa, fb, fab)
    if second:
        keep &= np.all(np.isfinite(fba), axis=1)
        fba = fba[keep]
    fa, fb, fab = fa[keep], fb[keep], fab[keep]
    n = fa.shape[0]
    if n < 2:
        raise ValueError(f"need at least 2 base rows with finite outputs; got {n}")
    if not np.ptp(np.concatenate([fa, fb])) > 0.0:
        raise ValueError("the output is constant over the sample (zero variance)")
    table = _row_table(fa, fb, fab, fba)
    s1, st, var, s2 = _indices_from_means(table.mean(axis=0), d, second)
    boot = bootstrap_row_means(table, n_boot, seed=seed)
    b1, bt, _, b2 = _indices_from_means(boot, d, second)
    s1_lo, s1_hi = percentile_ci(b1, confidence)
    st_lo, st_hi = percentile_ci(bt, confidence)
    s2_full = s2_ci = None
    if second:
        i, j = _pairs(d)
        s2_full = np.full((d, d), np.nan)
        s2_ci = np.full((d, d, 2), np.nan)
        s2_full[i, j] = s2
        s2_lo, s2_hi = percentile_ci(b2, confidence)
        s2_ci[i, j, 0], s2_ci[i, j, 1] = s2_lo, s2_hi
    return SobolResult(
        names=names,
        s1=s1,
        s1_ci=np.column_stack([s1_lo, s1_hi]),
        st=st,
        st_ci=np.column_stack([st_lo, st_hi]),
        variance=float(var),
        mean=float(np.mean(np.concatenate([fa, fb]))),
        n=n,
        n_dropped=int(np.count_nonzero(~keep)),
        n_boot=int(n_boot),
        confidence=float(confidence),
        s2=s2_full,
        s2_ci=s2_ci,
    )
