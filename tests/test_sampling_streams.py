"""The library-backed parts of sampling: scipy.stats distributions agree with the closed forms
they replaced (SCHEME_VERSION 1), and the MC stream is numpy's Philox keyed by (seed, dimension)
with the counter set from the global sample index."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import special

from jaxvib import sampling
from jaxvib.sampling import unit_samples
from jaxvib.study import VariedParameter, default_study


# The hand-written formulas of SCHEME_VERSION 1, kept here as the regression reference.
def _old_ppf(name, a, u):
    if name == "uniform":
        return a["low"] + u * (a["high"] - a["low"])
    if name == "normal":
        return a["mean"] + a["sd"] * special.ndtri(u)
    if name == "lognormal":
        return a["median"] * np.exp(a["sigma"] * special.ndtri(u))
    if name == "triangular":
        lo, c, hi = a["low"], a["mode"], a["high"]
        fc = (c - lo) / (hi - lo)
        left = lo + np.sqrt(u * (hi - lo) * (c - lo))
        right = hi - np.sqrt((1.0 - u) * (hi - lo) * (hi - c))
        return np.clip(np.where(u < fc, left, right), lo, hi)
    mu, sd, lo, hi = a["mean"], a["sd"], a["low"], a["high"]
    alpha, beta = (lo - mu) / sd, (hi - mu) / sd
    if alpha > 0:
        qa, qb = special.ndtr(-alpha), special.ndtr(-beta)
        z = -special.ndtri(qa - u * (qa - qb))
    else:
        pa, pb = special.ndtr(alpha), special.ndtr(beta)
        z = special.ndtri(pa + u * (pb - pa))
    return np.clip(mu + sd * z, lo, hi)


def _old_truncnormal_moments(mu, sd, lo, hi):
    alpha, beta = (lo - mu) / sd, (hi - mu) / sd
    if alpha > 0:
        m, v = _old_truncnormal_moments(-mu, sd, -hi, -lo)
        return -m, v
    mass = special.ndtr(beta) - special.ndtr(alpha)
    pdf_a = math.exp(-0.5 * alpha * alpha) / math.sqrt(2 * math.pi)
    pdf_b = math.exp(-0.5 * beta * beta) / math.sqrt(2 * math.pi)
    ratio = (pdf_a - pdf_b) / mass
    mean = mu + sd * ratio
    return mean, sd * sd * (1.0 + (alpha * pdf_a - beta * pdf_b) / mass - ratio * ratio)


def _old_moments(name, a):
    if name == "uniform":
        return 0.5 * (a["low"] + a["high"]), (a["high"] - a["low"]) ** 2 / 12.0
    if name == "normal":
        return a["mean"], a["sd"] ** 2
    if name == "lognormal":
        s2 = a["sigma"] ** 2
        return a["median"] * math.exp(0.5 * s2), math.expm1(s2) * a["median"] ** 2 * math.exp(s2)
    if name == "triangular":
        lo, c, hi = a["low"], a["mode"], a["high"]
        return (lo + c + hi) / 3.0, (lo * lo + c * c + hi * hi - lo * c - lo * hi - c * hi) / 18.0
    return _old_truncnormal_moments(a["mean"], a["sd"], a["low"], a["high"])


CASES = [
    ("uniform", {"low": 5e3, "high": 5e5}),
    ("normal", {"mean": -2.0, "sd": 0.3}),
    ("truncnormal", {"mean": 1.0, "sd": 2.0, "low": 0.5, "high": 4.0}),
    ("truncnormal", {"mean": 0.0, "sd": 1.0, "low": 6.0, "high": 9.0}),  # upper tail
    ("truncnormal", {"mean": 10.0, "sd": 1.0, "low": 4.0, "high": 9.5}),  # lower tail
    ("truncnormal", {"mean": 210e3, "sd": 10.5e3, "low": 178.5e3, "high": 241.5e3}),
    ("lognormal", {"median": 1308.0, "sigma": 0.25}),
    ("triangular", {"low": 45e3, "mode": 50e3, "high": 52.5e3}),
    ("triangular", {"low": 0.0, "mode": 0.0, "high": 1.0}),
    ("triangular", {"low": 1.0, "mode": 3.0, "high": 3.0}),
]
IDS = [f"{c[0]}-{i}" for i, c in enumerate(CASES)]
REL = 1e-12  # the bound the switch to scipy.stats must keep (issue 8.7)


@pytest.mark.parametrize(("name", "args"), CASES, ids=IDS)
def test_scipy_ppf_keeps_the_old_values(name, args):
    u = np.concatenate([[2.0**-54, 1e-12, 1e-9], np.linspace(1e-6, 1 - 1e-6, 20001)])
    new, old = sampling.ppf(name, args, u), _old_ppf(name, args, u)
    scale = np.maximum(np.abs(old), 1e-300)
    assert np.max(np.abs(new - old) / scale) <= REL


def test_far_tail_truncnormal_is_more_accurate_than_before():
    """Above u = 1 - 1e-6 in a 6..9 sigma tail the old formula lost digits (qa - u (qa - qb)
    cancels); scipy's value solves Q(z) = q to round-off (checked with mpmath)."""
    mp = pytest.importorskip("mpmath")
    mp.mp.dps = 60
    u = 1.0 - 2.0**-53
    got = float(sampling.ppf("truncnormal", {"mean": 0.0, "sd": 1.0, "low": 6.0, "high": 9.0}, u))
    qa, qb = 1 - mp.ncdf(6), 1 - mp.ncdf(9)
    target = qa - mp.mpf(u) * (qa - qb)
    ref = float(mp.findroot(lambda z: mp.erfc(z / mp.sqrt(2)) / 2 - target, (8.9, 9.0), "anderson"))
    assert abs(got - ref) <= 4 * np.finfo(float).eps * ref


@pytest.mark.parametrize(("name", "args"), CASES, ids=IDS)
def test_scipy_moments_and_support_keep_the_old_values(name, args):
    mean, var = _old_moments(name, args)
    vp = VariedParameter("x", {"x": 0.0}, name, args)
    assert vp.mean() == pytest.approx(mean, rel=REL, abs=1e-300)
    assert vp.variance() == pytest.approx(var, rel=1e-11)
    lo, hi = vp.support()
    if name in ("uniform", "truncnormal", "triangular"):
        assert (lo, hi) == (args["low"], args["high"])
    else:
        assert hi == math.inf and lo == (0.0 if name == "lognormal" else -math.inf)


def test_varied_parameter_exposes_the_frozen_distribution():
    vp = default_study().varied[0]
    assert vp.dist.support() == (vp.args["low"], vp.args["high"])
    assert vp.mean() == pytest.approx(0.5 * (vp.args["low"] + vp.args["high"]), rel=1e-15)


def test_mc_is_philox_keyed_by_seed_and_dimension():
    """Independent construction: one Philox stream per dimension drawn from counter 0."""
    seed, n, d = 77, 1001, 3
    got = unit_samples("mc", d, seed, 0, n, n)
    for j in range(d):
        words = np.random.SeedSequence([seed, sampling._STREAM_MC, j]).generate_state(2, np.uint64)
        raw = np.random.Philox(key=words).random_raw(n)
        expected = ((raw >> np.uint64(11)).astype(float) + 0.5) * 2.0**-53
        np.testing.assert_array_equal(got[:, j], expected)


@pytest.mark.parametrize("design", ["mc", "lhs"])
def test_rows_do_not_depend_on_chunk_boundaries(design):
    """Chunks starting at every residue of the Philox counter (i % 4) give the same rows."""
    n = 71
    whole = unit_samples(design, 2, 5, 0, n, n)
    for size in (1, 3, 5, 7, 64):
        parts = [unit_samples(design, 2, 5, a, min(a + size, n), n) for a in range(0, n, size)]
        np.testing.assert_array_equal(np.concatenate(parts), whole)


def test_scheme_version_is_bumped():
    assert sampling.SCHEME_VERSION == 2


def test_sampling_takes_primitives_not_a_study():
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(sampling))
    imported = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not [m for m in imported if m and m.startswith("jaxvib")], imported
    study = default_study().replace(design="mc", n_samples=100)
    dists = {v.name: v.dist for v in study.varied}
    direct = sampling.sample_inputs("mc", dists, study.seed, 10, 40, 100)
    via = study.sample_inputs(10, 40)
    assert list(via) == list(study.varied_names)
    for name in study.varied_names:
        np.testing.assert_array_equal(direct[name], via[name])
