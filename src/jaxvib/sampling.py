"""Distributions and sample designs, keyed by (seed, global sample index): numpy/scipy only.

This module takes primitives (a design name, frozen ``scipy.stats`` distributions, sizes and a
seed), never a study: :meth:`jaxvib.study.Study.sample_inputs` calls it.

Every design here is a pure function of ``(seed, sample index, n_total)``: the values of sample
``i`` do not depend on which chunk asks for it, in which order, or in which process. A driver
may therefore cut a study into chunks of any size and compute them in any order (or resume a
killed run) and still get the same rows. Nothing here starts a JAX computation, so sampling may
run in a thread beside the JAX evaluator.

Designs (``unit_samples``), points in the open unit cube (0, 1)^d:

``mc``
    plain Monte Carlo. Dimension ``j`` is numpy's counter-based ``Philox`` generator keyed by
    a ``SeedSequence`` of (seed, j); output word ``i`` of that stream (counter ``i // 4``,
    word ``i % 4``) is sample ``i``, its top 53 bits mapped to ``(k + 0.5) / 2**53``.
    Prefix-stable: row ``i`` does not depend on ``n_total``.
``lhs``
    Latin hypercube over ``n_total`` points. In dimension ``j`` sample ``i`` falls in stratum
    ``pi_j(i)`` of ``n_total`` equal strata, where ``pi_j`` is a keyed pseudo-random
    permutation of ``0..n_total-1`` evaluated per index (a 6-round Feistel network on the
    smallest even-bit power of two >= n_total, with cycle-walking), and sits at a uniform
    (Philox, as ``mc``, on its own stream) position inside its stratum. Memory is O(chunk),
    never O(n_total). Exactly one of the ``n_total`` points lies in each stratum of each
    dimension. NOT prefix-stable: every row depends on ``n_total``.
``sobol``
    scrambled Sobol (``scipy.stats.qmc.Sobol(d, scramble=True, bits=30)``, LMS + digital shift
    seeded from the study seed), point ``i`` being the ``i``-th point of the sequence
    (``fast_forward``), moved to the centre of its 2**-30 cell so it lies strictly inside (0, 1).
    Prefix-stable. Any ``n_total`` up to 2**30 is accepted; the balance properties hold exactly
    only when ``n_total`` is a power of two, so :func:`design_notes` says so for other sizes.
    The scrambling comes from scipy: rows are reproducible with the same scipy minor version.

Sizes are bounded (:data:`MAX_SAMPLES`): 2**40 for ``mc`` and ``lhs`` (about 1.1e12 rows, far
beyond any store; keeps an LHS stratum index plus its jitter exact in float64) and 2**30 (the
generator's bit depth) for ``sobol``.

Correlated inputs (:func:`sample_inputs` with ``correlation``): a Gaussian copula. With ``L``
the Cholesky factor of the (d, d) correlation matrix ``R``, each row's unit point ``u`` becomes
``z = Phi^-1(u) L^T``, ``u' = Phi(z)`` and then each input's ppf (upper tails through the
survival function, so no value rounds to an infinite quantile). ``R`` is the correlation of
the normal scores ``Phi^-1(F_j(x_j))``; Spearman's rank correlation is ``(6/pi) asin(R/2)``.
The transform is row-wise, so rows stay keyed by (seed, global index) for every design.

Distributions: frozen ``scipy.stats`` objects (:func:`frozen`), parameters in the input's units:

==============  ==========================  ==================================================
name            parameters                  meaning (scipy.stats object)
==============  ==========================  ==================================================
``uniform``     ``low``, ``high``           uniform on [low, high] (``uniform``)
``normal``      ``mean``, ``sd``            normal (``norm``)
``truncnormal`` ``mean``, ``sd``,           normal(mean, sd) conditioned on [low, high]
                ``low``, ``high``           (mean and sd are the parent normal's; ``truncnorm``)
``lognormal``   ``median``, ``sigma``       exp(N(ln median, sigma**2)); sigma is the sd of
                                            ln X (CV = sqrt(exp(sigma^2) - 1); ``lognorm``)
``triangular``  ``low``, ``mode``, ``high`` triangular with that mode (``triang``)
==============  ==========================  ==================================================
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from functools import lru_cache

import numpy as np

DESIGNS = ("mc", "lhs", "sobol")
DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high"),
    "normal": ("mean", "sd"),
    "truncnormal": ("mean", "sd", "low", "high"),
    "lognormal": ("median", "sigma"),
    "triangular": ("low", "mode", "high"),
}
# 1: SplitMix-hash MC and LHS jitter. 2: Philox MC and LHS jitter (Sobol, LHS strata unchanged).
SCHEME_VERSION = 2  # bump when a design's values for a given (seed, index) change
SOBOL_BITS = 30
MAX_SAMPLES = {"mc": 2**40, "lhs": 2**40, "sobol": 2**SOBOL_BITS}
PREFIX_STABLE = {"mc": True, "lhs": False, "sobol": True}
GROWTH_REFUSAL = {
    "lhs": "a Latin hypercube stratifies all n_samples points at once (sample i's stratum "
    "is a permutation of 0..n_samples-1), so every row changes with n_samples; run a new study",
}
MIN_TRUNCATED_MASS = 1e-12  # a truncnormal interval must hold at least this much normal mass

_U64 = np.uint64
_STREAM_MC, _STREAM_LHS_PERM, _STREAM_LHS_JITTER, _STREAM_SOBOL = 1, 2, 3, 4


# ---------------------------------------------------------------------------------------------
# distributions


@lru_cache(maxsize=1024)
def _frozen(distribution: str, items: tuple[tuple[str, float], ...]):
    from scipy import stats  # scipy.stats: heavy, and a study's validation never needs it

    a = dict(items)
    if distribution == "uniform":
        return stats.uniform(loc=a["low"], scale=a["high"] - a["low"])
    if distribution == "normal":
        return stats.norm(loc=a["mean"], scale=a["sd"])
    if distribution == "lognormal":
        return stats.lognorm(s=a["sigma"], scale=a["median"])
    if distribution == "triangular":
        width = a["high"] - a["low"]
        return stats.triang(c=(a["mode"] - a["low"]) / width, loc=a["low"], scale=width)
    if distribution == "truncnormal":
        mu, sd = a["mean"], a["sd"]
        return stats.truncnorm((a["low"] - mu) / sd, (a["high"] - mu) / sd, loc=mu, scale=sd)
    raise ValueError(f"unknown distribution {distribution!r}; known: {', '.join(DISTRIBUTIONS)}")


def frozen(distribution: str, args: Mapping[str, float]):
    """The frozen ``scipy.stats`` distribution ``distribution`` with ``args`` (cached)."""
    return _frozen(distribution, tuple(sorted((k, float(v)) for k, v in args.items())))


def ppf(distribution: str, args: Mapping[str, float], u: np.ndarray) -> np.ndarray:
    """Inverse CDF at ``u`` in (0, 1), clipped to the support; float64 array."""
    return _ppf(frozen(distribution, args), np.asarray(u, dtype=np.float64))


def _ppf(dist, u: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
    """ppf(u); where ``q`` (= 1 - u, accurate) is given and u > 1/2, isf(q) instead."""
    x = np.asarray(dist.ppf(u), dtype=np.float64)
    if q is not None:
        upper = u > 0.5
        if upper.any():
            x[upper] = dist.isf(q[upper])
    lo, hi = dist.support()
    return np.clip(x, lo, hi) if math.isfinite(lo) or math.isfinite(hi) else x


def truncated_mass(args: Mapping[str, float]) -> float:
    """Probability the parent normal of a truncnormal gives to [low, high] (math.erfc: the
    validation of a study imports no scipy)."""
    mu, sd, lo, hi = args["mean"], args["sd"], args["low"], args["high"]
    alpha, beta = (lo - mu) / sd, (hi - mu) / sd
    if alpha > 0:  # upper tail: differences of survival functions keep their digits
        return 0.5 * (math.erfc(alpha / math.sqrt(2)) - math.erfc(beta / math.sqrt(2)))
    return 0.5 * (math.erfc(-beta / math.sqrt(2)) - math.erfc(-alpha / math.sqrt(2)))


# ---------------------------------------------------------------------------------------------
# counter-keyed uniform streams (numpy's Philox)


@lru_cache(maxsize=4096)
def _key(seed: int, *words: int) -> tuple[int, int]:
    """A 128-bit Philox key from the seed and stream words (stable across processes)."""
    state = np.random.SeedSequence([int(seed), *map(int, words)]).generate_state(2, _U64)
    return int(state[0]), int(state[1])


def _to_unit(bits: np.ndarray) -> np.ndarray:
    """uint64 -> float64 in the OPEN interval (0, 1): ((bits >> 11) + 0.5) / 2**53 (numpy's
    ``Generator.random`` can return 0.0, whose normal quantile is -inf)."""
    return ((bits >> _U64(11)).astype(np.float64) + 0.5) * (2.0**-53)


def _stream(key: tuple[int, int], start: int, stop: int) -> np.ndarray:
    """Words ``start..stop-1`` of the Philox stream under ``key`` (uint64): word i is word
    i % 4 of the block after counter i // 4, whatever the chunk."""
    bg = np.random.Philox(key=np.array(key, dtype=_U64), counter=start // 4)
    skip = start % 4
    return bg.random_raw(stop - start + skip)[skip:]


def _mc(n_dims: int, seed: int, start: int, stop: int) -> np.ndarray:
    out = np.empty((stop - start, n_dims))
    for j in range(n_dims):
        out[:, j] = _to_unit(_stream(_key(seed, _STREAM_MC, j), start, stop))
    return out


# ---------------------------------------------------------------------------------------------
# Latin hypercube: a keyed permutation evaluated per index. Hand-written because no library
# evaluates a keyed permutation of 0..n-1 at given indices in O(chunk) memory (numpy's
# permutation is O(n_total)); the Feistel round function is a SplitMix64-style keyed mixer.


_GAMMA, _MASK64 = 0x9E3779B97F4A7C15, (1 << 64) - 1


def _mix64(z: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser: a bijection of uint64 with full avalanche (wrapping)."""
    z = (z ^ (z >> _U64(30))) * _U64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> _U64(27))) * _U64(0x94D049BB133111EB)
    return z ^ (z >> _U64(31))


def _round(key: int, x: np.ndarray) -> np.ndarray:
    """The Feistel round function: ``x`` (uint64) hashed under ``key``, two mixing rounds."""
    with np.errstate(over="ignore"):
        k1, k2 = _U64(key & _MASK64), _mix64(_U64((key ^ _GAMMA) & _MASK64))
        return _mix64(_mix64(x * _U64(_GAMMA) + k1) ^ k2)


def _feistel(x: np.ndarray, half_bits: int, round_keys: list[int]) -> np.ndarray:
    """A balanced Feistel bijection of [0, 2**(2*half_bits)) (uint64 array in, out)."""
    mask = _U64((1 << half_bits) - 1)
    hb = _U64(half_bits)
    left, right = x >> hb, x & mask
    for rk in round_keys:
        left, right = right, left ^ (_round(rk, right) & mask)
    return (left << hb) | right


def permutation(seed: int, stream: int, n: int, idx: np.ndarray) -> np.ndarray:
    """``pi(idx)`` for a keyed pseudo-random permutation ``pi`` of 0..n-1 (uint64 in, out).

    A Feistel network on 2**(2h) >= n values, cycle-walked until the image lies below n; the
    walk stays on ``idx``'s cycle, so it ends and keeps the map a bijection of 0..n-1.
    """
    half_bits = max(1, math.ceil(math.log2(max(n, 2)) / 2))
    while (1 << (2 * half_bits)) < n:  # guard against log2 rounding
        half_bits += 1
    round_keys = [_key(seed, stream, r)[0] for r in range(6)]
    x = _feistel(np.asarray(idx, dtype=_U64), half_bits, round_keys)
    bad = x >= _U64(n)
    while bad.any():
        x[bad] = _feistel(x[bad], half_bits, round_keys)
        bad = x >= _U64(n)
    return x


def _lhs(n_dims: int, seed: int, start: int, stop: int, n_total: int) -> np.ndarray:
    idx = np.arange(start, stop, dtype=_U64)
    out = np.empty((stop - start, n_dims))
    top = np.nextafter(1.0, 0.0)
    for j in range(n_dims):
        stratum = permutation(seed, _STREAM_LHS_PERM * 1_000_003 + j, n_total, idx)
        jitter = _to_unit(_stream(_key(seed, _STREAM_LHS_JITTER, j), start, stop))
        out[:, j] = np.minimum((stratum.astype(np.float64) + jitter) / n_total, top)
    return out


# ---------------------------------------------------------------------------------------------
# scrambled Sobol

_SOBOL_CACHE: dict[tuple[int, int], tuple[object, int]] = {}
_SOBOL_LOCK = threading.Lock()


def _sobol_engine(n_dims: int, seed: int):
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _STREAM_SOBOL, n_dims]))
    from scipy.stats import qmc

    return qmc.Sobol(n_dims, scramble=True, bits=SOBOL_BITS, rng=rng)


def _sobol(n_dims: int, seed: int, start: int, stop: int) -> np.ndarray:
    """Points start..stop-1 of the scrambled sequence; an engine is cached per (d, seed) so
    chunks asked in increasing order cost O(chunk), others a fast_forward from 0."""
    with _SOBOL_LOCK:
        engine, position = _SOBOL_CACHE.pop((n_dims, seed), (None, 0))
        if engine is None or position > start:
            engine, position = _sobol_engine(n_dims, seed), 0
        if start > position:
            engine.fast_forward(start - position)
        n = stop - start
        if start == 0 and n & (n - 1):
            # scipy warns when a first draw is not a power of two; draw the largest power of
            # two first (same points, no process-global warning filters touched from a thread)
            head = 1 << (n.bit_length() - 1)
            pts = np.concatenate([engine.random(head), engine.random(n - head)])
        else:
            pts = engine.random(n)
        _SOBOL_CACHE[(n_dims, seed)] = (engine, stop)
        if len(_SOBOL_CACHE) > 8:
            _SOBOL_CACHE.pop(next(iter(_SOBOL_CACHE)))
    return pts + 2.0 ** -(SOBOL_BITS + 1)


# ---------------------------------------------------------------------------------------------
# public entry points


def unit_samples(
    design: str, n_dims: int, seed: int, start: int, stop: int, n_total: int
) -> np.ndarray:
    """Points ``start..stop-1`` of ``design`` over ``n_total`` points in (0, 1)^n_dims.

    Shape (stop - start, n_dims), float64. A pure function of (design, seed, index, n_total);
    of (design, seed, index) alone for the prefix-stable designs (``PREFIX_STABLE``).
    """
    if design not in DESIGNS:
        raise ValueError(f"unknown design {design!r}; known: {', '.join(DESIGNS)}")
    if not (0 <= start <= stop <= n_total):
        raise ValueError(f"need 0 <= start <= stop <= n_total; got {start}, {stop}, {n_total}")
    if n_total > MAX_SAMPLES[design]:
        raise ValueError(f"{design}: n_total must be <= {MAX_SAMPLES[design]}; got {n_total}")
    if n_dims < 1:
        raise ValueError(f"n_dims must be >= 1; got {n_dims}")
    if stop == start:
        return np.empty((0, n_dims))
    if design == "mc":
        return _mc(n_dims, seed, start, stop)
    if design == "lhs":
        return _lhs(n_dims, seed, start, stop, n_total)
    return _sobol(n_dims, seed, start, stop)


def correlate(u: np.ndarray, cholesky: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian copula of unit rows ``u`` (n, d) with the lower Cholesky factor of R:
    (u', q') with u' = Phi(Phi^-1(u) L^T) and q' = 1 - u' computed without cancellation."""
    from scipy import special

    z = special.ndtri(u) @ np.asarray(cholesky, dtype=np.float64).T
    tiny = np.finfo(np.float64).tiny  # |z| <= sqrt(d) * 8.3: Phi stays > 0 for d < 20
    return np.maximum(special.ndtr(z), tiny), np.maximum(special.ndtr(-z), tiny)


def sample_inputs(
    design: str,
    dists: Mapping[str, object],
    seed: int,
    start: int,
    stop: int,
    n_total: int,
    correlation: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """float64 values of each input for global sample ids ``start..stop-1``.

    ``dists`` maps input names (in sample-dimension order) to frozen scipy.stats
    distributions; ``correlation`` is None (independent) or the (d, d) normal-scores
    correlation matrix of a Gaussian copula over them (module doc). Any chunking gives the
    same values.
    """
    names = list(dists)
    u = unit_samples(design, len(names), seed, start, stop, n_total)
    if correlation is None:
        return {name: _ppf(dists[name], u[:, j]) for j, name in enumerate(names)}
    u, q = correlate(u, np.linalg.cholesky(np.asarray(correlation, dtype=np.float64)))
    return {name: _ppf(dists[name], u[:, j], q[:, j]) for j, name in enumerate(names)}


def design_notes(design: str, n_total: int) -> tuple[str, ...]:
    """Advice about a design at this size (empty when there is none); for the CLI to print."""
    if design == "sobol" and n_total & (n_total - 1):
        lo = 1 << (n_total.bit_length() - 1)
        return (
            f"sobol: n_samples={n_total} is not a power of two; Sobol balance holds exactly only "
            f"for 2**m points (e.g. {lo} or {2 * lo})",
        )
    return ()
