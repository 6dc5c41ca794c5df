"""Distributions and sample designs, keyed by (seed, global sample index): numpy only, no JAX.

Every design here is a pure function of ``(seed, sample index, n_total)``: the values of sample
``i`` do not depend on which chunk asks for it, in which order, or in which process. The engine
may therefore cut a study into chunks of any size and compute them in any order (or resume a
killed run) and still get the same rows. Nothing here starts a JAX computation, so sampling may
run in a thread beside the JAX engine.

Designs (``unit_samples``), points in the open unit cube (0, 1)^d:

``mc``
    plain Monte Carlo. ``u[i, j]`` is a counter-based hash of (seed, i, j): a SplitMix64-style
    bijective 64-bit mixer (two rounds, keyed by a ``numpy.random.SeedSequence`` of the seed
    and the dimension), its top 53 bits mapped to ``(k + 0.5) / 2**53``.
``lhs``
    Latin hypercube over ``n_total`` points. In dimension ``j`` sample ``i`` falls in stratum
    ``pi_j(i)`` of ``n_total`` equal strata, where ``pi_j`` is a keyed pseudo-random
    permutation of ``0..n_total-1`` evaluated per index (a 6-round Feistel network on the
    smallest even-bit power of two >= n_total, with cycle-walking), and sits at a uniform
    (``mc``-style hashed) position inside its stratum. Memory is O(chunk), never O(n_total).
    Exactly one of the ``n_total`` points lies in each stratum of each dimension.
``sobol``
    scrambled Sobol (``scipy.stats.qmc.Sobol(d, scramble=True, bits=30)``, LMS + digital shift
    seeded from the study seed), point ``i`` being the ``i``-th point of the sequence
    (``fast_forward``), moved to the centre of its 2**-30 cell so it lies strictly inside (0, 1).
    Point ``i`` does not depend on ``n_total``. Any ``n_total`` is accepted; the balance
    properties (each dyadic box of volume 2**m / n holds exactly its share of points) hold
    exactly only when ``n_total`` is a power of two, so :func:`design_notes` says so for other
    sizes. The scrambling comes from scipy: rows are reproducible with the same scipy minor
    version (the study hash records it for Sobol studies).

Distributions (``ppf``/``mean``/``variance``, parameters in the units of the input):

==============  ==========================  ==================================================
name            parameters                  meaning
==============  ==========================  ==================================================
``uniform``     ``low``, ``high``           uniform on [low, high]
``normal``      ``mean``, ``sd``            normal
``truncnormal`` ``mean``, ``sd``,           normal(mean, sd) conditioned on [low, high]
                ``low``, ``high``           (mean and sd are the parent normal's)
``lognormal``   ``median``, ``sigma``       exp(N(ln median, sigma**2)); sigma is the sd of
                                            ln X (dimensionless; CV = sqrt(exp(sigma^2) - 1))
``triangular``  ``low``, ``mode``, ``high`` triangular with that mode
==============  ==========================  ==================================================
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from scipy import special

if TYPE_CHECKING:  # pragma: no cover
    from jaxvib.study import Study

DESIGNS = ("mc", "lhs", "sobol")
DISTRIBUTIONS: dict[str, tuple[str, ...]] = {
    "uniform": ("low", "high"),
    "normal": ("mean", "sd"),
    "truncnormal": ("mean", "sd", "low", "high"),
    "lognormal": ("median", "sigma"),
    "triangular": ("low", "mode", "high"),
}
SCHEME_VERSION = 1  # bump when a design's values for a given (seed, index) change
SOBOL_BITS = 30
MIN_TRUNCATED_MASS = 1e-12  # a truncnormal interval must hold at least this much normal mass

_U64 = np.uint64
_MASK64 = (1 << 64) - 1
_GAMMA = 0x9E3779B97F4A7C15
_STREAM_MC, _STREAM_LHS_PERM, _STREAM_LHS_JITTER, _STREAM_SOBOL = 1, 2, 3, 4


# ---------------------------------------------------------------------------------------------
# distributions


def ppf(distribution: str, args: Mapping[str, float], u: np.ndarray) -> np.ndarray:
    """Inverse CDF of ``distribution`` with ``args`` at ``u`` in (0, 1); float64 array."""
    u = np.asarray(u, dtype=np.float64)
    a = args
    if distribution == "uniform":
        return a["low"] + u * (a["high"] - a["low"])
    if distribution == "normal":
        return a["mean"] + a["sd"] * special.ndtri(u)
    if distribution == "lognormal":
        return a["median"] * np.exp(a["sigma"] * special.ndtri(u))
    if distribution == "triangular":
        lo, c, hi = a["low"], a["mode"], a["high"]
        fc = (c - lo) / (hi - lo)
        left = lo + np.sqrt(u * (hi - lo) * (c - lo))
        right = hi - np.sqrt((1.0 - u) * (hi - lo) * (hi - c))
        return np.clip(np.where(u < fc, left, right), lo, hi)
    if distribution == "truncnormal":
        mu, sd, lo, hi = a["mean"], a["sd"], a["low"], a["high"]
        alpha, beta = (lo - mu) / sd, (hi - mu) / sd
        if alpha > 0:  # interval in the upper tail: work with survival functions (accuracy)
            qa, qb = special.ndtr(-alpha), special.ndtr(-beta)
            z = -special.ndtri(qa - u * (qa - qb))
        else:
            pa, pb = special.ndtr(alpha), special.ndtr(beta)
            z = special.ndtri(pa + u * (pb - pa))
        return np.clip(mu + sd * z, lo, hi)
    raise ValueError(f"unknown distribution {distribution!r}; known: {', '.join(DISTRIBUTIONS)}")


def _truncnormal_moments(mu: float, sd: float, lo: float, hi: float) -> tuple[float, float]:
    alpha, beta = (lo - mu) / sd, (hi - mu) / sd
    if alpha > 0:  # reflect into the lower tail, where ndtr differences are accurate
        m, v = _truncnormal_moments(-mu, sd, -hi, -lo)
        return -m, v
    mass = special.ndtr(beta) - special.ndtr(alpha)
    pdf_a = math.exp(-0.5 * alpha * alpha) / math.sqrt(2 * math.pi)
    pdf_b = math.exp(-0.5 * beta * beta) / math.sqrt(2 * math.pi)
    ratio = (pdf_a - pdf_b) / mass
    a_term = alpha * pdf_a if math.isfinite(alpha) else 0.0
    b_term = beta * pdf_b if math.isfinite(beta) else 0.0
    mean = mu + sd * ratio
    var = sd * sd * (1.0 + (a_term - b_term) / mass - ratio * ratio)
    return float(mean), float(var)


def dist_mean(distribution: str, args: Mapping[str, float]) -> float:
    """Mean of the distribution (closed form)."""
    a = args
    if distribution == "uniform":
        return 0.5 * (a["low"] + a["high"])
    if distribution == "normal":
        return float(a["mean"])
    if distribution == "lognormal":
        return a["median"] * math.exp(0.5 * a["sigma"] ** 2)
    if distribution == "triangular":
        return (a["low"] + a["mode"] + a["high"]) / 3.0
    if distribution == "truncnormal":
        return _truncnormal_moments(a["mean"], a["sd"], a["low"], a["high"])[0]
    raise ValueError(f"unknown distribution {distribution!r}")


def dist_variance(distribution: str, args: Mapping[str, float]) -> float:
    """Variance of the distribution (closed form)."""
    a = args
    if distribution == "uniform":
        return (a["high"] - a["low"]) ** 2 / 12.0
    if distribution == "normal":
        return float(a["sd"]) ** 2
    if distribution == "lognormal":
        s2 = a["sigma"] ** 2
        return math.expm1(s2) * a["median"] ** 2 * math.exp(s2)
    if distribution == "triangular":
        lo, c, hi = a["low"], a["mode"], a["high"]
        return (lo * lo + c * c + hi * hi - lo * c - lo * hi - c * hi) / 18.0
    if distribution == "truncnormal":
        return _truncnormal_moments(a["mean"], a["sd"], a["low"], a["high"])[1]
    raise ValueError(f"unknown distribution {distribution!r}")


def support(distribution: str, args: Mapping[str, float]) -> tuple[float, float]:
    """(lowest, highest) value the distribution can take (closed interval; may be +-inf)."""
    if distribution in ("uniform", "truncnormal", "triangular"):
        return float(args["low"]), float(args["high"])
    if distribution == "normal":
        return -math.inf, math.inf
    if distribution == "lognormal":
        return 0.0, math.inf  # open at 0
    raise ValueError(f"unknown distribution {distribution!r}")


def truncated_mass(args: Mapping[str, float]) -> float:
    """Probability the parent normal of a truncnormal gives to [low, high]."""
    mu, sd, lo, hi = args["mean"], args["sd"], args["low"], args["high"]
    alpha, beta = (lo - mu) / sd, (hi - mu) / sd
    if alpha > 0:
        return float(special.ndtr(-alpha) - special.ndtr(-beta))
    return float(special.ndtr(beta) - special.ndtr(alpha))


# ---------------------------------------------------------------------------------------------
# counter-based hashing


@lru_cache(maxsize=4096)
def _key(seed: int, *words: int) -> int:
    """A 64-bit key from the seed and stream words (stable across processes and platforms)."""
    return int(np.random.SeedSequence([int(seed), *map(int, words)]).generate_state(1, _U64)[0])


def _mix64(z: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser: a bijection of uint64 with full avalanche (wrapping arithmetic)."""
    with np.errstate(over="ignore"):
        return _mix64_raw(z)


def _mix64_raw(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> _U64(30))) * _U64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> _U64(27))) * _U64(0x94D049BB133111EB)
    return z ^ (z >> _U64(31))


def _hash(key: int, counter: np.ndarray) -> np.ndarray:
    """uint64 hash of ``counter`` (uint64 array) under ``key``; two keyed mixing rounds."""
    with np.errstate(over="ignore"):
        k1, k2 = _U64(key & _MASK64), _mix64(_U64((key ^ _GAMMA) & _MASK64))
        z = _mix64(counter * _U64(_GAMMA) + k1)
        return _mix64(z ^ k2)


def _to_unit(bits: np.ndarray) -> np.ndarray:
    """uint64 -> float64 in (0, 1): ((bits >> 11) + 0.5) / 2**53."""
    return ((bits >> _U64(11)).astype(np.float64) + 0.5) * (2.0**-53)


def _indices(start: int, stop: int) -> np.ndarray:
    return np.arange(start, stop, dtype=np.uint64)


def _mc(n_dims: int, seed: int, start: int, stop: int) -> np.ndarray:
    idx = _indices(start, stop)
    out = np.empty((stop - start, n_dims))
    for j in range(n_dims):
        out[:, j] = _to_unit(_hash(_key(seed, _STREAM_MC, j), idx))
    return out


# ---------------------------------------------------------------------------------------------
# Latin hypercube: a keyed permutation evaluated per index


def _feistel(x: np.ndarray, half_bits: int, round_keys: list[int]) -> np.ndarray:
    """A balanced Feistel bijection of [0, 2**(2*half_bits)) (uint64 array in, out)."""
    mask = _U64((1 << half_bits) - 1)
    hb = _U64(half_bits)
    left, right = x >> hb, x & mask
    for rk in round_keys:
        left, right = right, left ^ (_hash(rk, right) & mask)
    return (left << hb) | right


def permutation(seed: int, stream: int, n: int, idx: np.ndarray) -> np.ndarray:
    """``pi(idx)`` for a keyed pseudo-random permutation ``pi`` of 0..n-1 (uint64 in, out).

    A Feistel network on 2**(2h) >= n values, cycle-walked until the image lies below n; the
    walk stays on ``idx``'s cycle, so it ends and keeps the map a bijection of 0..n-1.
    """
    half_bits = max(1, math.ceil(math.log2(max(n, 2)) / 2))
    while (1 << (2 * half_bits)) < n:  # guard against log2 rounding
        half_bits += 1
    round_keys = [_key(seed, stream, r) for r in range(6)]
    x = _feistel(np.asarray(idx, dtype=np.uint64), half_bits, round_keys)
    bad = x >= _U64(n)
    while bad.any():
        x[bad] = _feistel(x[bad], half_bits, round_keys)
        bad = x >= _U64(n)
    return x


def _lhs(n_dims: int, seed: int, start: int, stop: int, n_total: int) -> np.ndarray:
    idx = _indices(start, stop)
    out = np.empty((stop - start, n_dims))
    top = np.nextafter(1.0, 0.0)
    for j in range(n_dims):
        stratum = permutation(seed, _STREAM_LHS_PERM * 1_000_003 + j, n_total, idx)
        jitter = _to_unit(_hash(_key(seed, _STREAM_LHS_JITTER, j), idx))
        out[:, j] = np.minimum((stratum.astype(np.float64) + jitter) / n_total, top)
    return out


# ---------------------------------------------------------------------------------------------
# scrambled Sobol

_SOBOL_CACHE: dict[tuple[int, int], tuple[object, int]] = {}
_SOBOL_LOCK = threading.Lock()


def _sobol_engine(n_dims: int, seed: int):
    from scipy.stats import qmc

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _STREAM_SOBOL, n_dims]))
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

    Shape (stop - start, n_dims), float64. A pure function of (design, seed, index, n_total).
    """
    if design not in DESIGNS:
        raise ValueError(f"unknown design {design!r}; known: {', '.join(DESIGNS)}")
    if not (0 <= start <= stop <= n_total):
        raise ValueError(f"need 0 <= start <= stop <= n_total; got {start}, {stop}, {n_total}")
    if n_dims < 1:
        raise ValueError(f"n_dims must be >= 1; got {n_dims}")
    if stop == start:
        return np.empty((0, n_dims))
    if design == "mc":
        return _mc(n_dims, seed, start, stop)
    if design == "lhs":
        return _lhs(n_dims, seed, start, stop, n_total)
    if n_total > 2**SOBOL_BITS:
        raise ValueError(f"sobol: at most 2**{SOBOL_BITS} points; got n_total={n_total}")
    return _sobol(n_dims, seed, start, stop)


def sample_inputs(study: Study, start: int, stop: int) -> dict[str, np.ndarray]:
    """float64 values of every varied input for global sample ids ``start..stop-1``.

    Keys in ``study.varied_names`` order. Any chunking gives the same values.
    """
    u = unit_samples(study.design, len(study.varied), study.seed, start, stop, study.n_samples)
    return {vp.name: vp.ppf(u[:, j]) for j, vp in enumerate(study.varied)}


def design_notes(design: str, n_total: int) -> tuple[str, ...]:
    """Advice about a design at this size (empty when there is none); for the CLI to print."""
    if design == "sobol" and n_total & (n_total - 1):
        lo = 1 << (n_total.bit_length() - 1)
        return (
            f"sobol: n_samples={n_total} is not a power of two; Sobol balance holds exactly only "
            f"for 2**m points (e.g. {lo} or {2 * lo})",
        )
    return ()
