"""Distributions against scipy.stats and closed forms; designs fill the unit cube as they
should; every design gives the same values whatever the chunking or chunk order."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from jaxvib import sampling
from jaxvib.sampling import permutation, ppf, truncated_mass, unit_samples
from jaxvib.study import VariedParameter, default_study, parse_study_text

# (name, args, the same distribution in scipy.stats)
CASES = [
    ("uniform", {"low": 5e3, "high": 5e5}, stats.uniform(loc=5e3, scale=5e5 - 5e3)),
    ("normal", {"mean": -2.0, "sd": 0.3}, stats.norm(loc=-2.0, scale=0.3)),
    (
        "truncnormal",
        {"mean": 1.0, "sd": 2.0, "low": 0.5, "high": 4.0},
        stats.truncnorm((0.5 - 1.0) / 2.0, (4.0 - 1.0) / 2.0, loc=1.0, scale=2.0),
    ),
    (  # interval far in the upper tail: exercises the survival-function branch
        "truncnormal",
        {"mean": 0.0, "sd": 1.0, "low": 6.0, "high": 9.0},
        stats.truncnorm(6.0, 9.0),
    ),
    (  # one-sided: lower tail only
        "truncnormal",
        {"mean": 10.0, "sd": 1.0, "low": 4.0, "high": 9.5},
        stats.truncnorm(-6.0, -0.5, loc=10.0, scale=1.0),
    ),
    ("lognormal", {"median": 1308.0, "sigma": 0.25}, stats.lognorm(s=0.25, scale=1308.0)),
    (
        "triangular",
        {"low": 45e3, "mode": 50e3, "high": 52.5e3},
        stats.triang(c=5e3 / 7.5e3, loc=45e3, scale=7.5e3),
    ),
    ("triangular", {"low": 0.0, "mode": 0.0, "high": 1.0}, stats.triang(c=0.0)),
]
IDS = [f"{c[0]}-{i}" for i, c in enumerate(CASES)]


def _input(name, args) -> VariedParameter:
    """A varied input with this distribution (moments and support are the input's)."""
    return VariedParameter("x", {"x": 0.0}, name, args)


@pytest.mark.parametrize(("name", "args", "ref"), CASES, ids=IDS)
def test_mean_variance_closed_form_match_scipy(name, args, ref):
    vp = _input(name, args)
    assert vp.mean() == pytest.approx(ref.mean(), rel=1e-10, abs=1e-12)
    assert vp.variance() == pytest.approx(ref.var(), rel=1e-8)


@pytest.mark.parametrize(("name", "args", "ref"), CASES, ids=IDS)
def test_support_and_truncated_mass_are_scipys(name, args, ref):
    """The closed forms a study's validation uses (no scipy.stats import) against scipy."""
    # scipy's ends are loc + a * scale: the given end up to its rounding (a few ulps)
    want = tuple(float(v) for v in ref.support())
    assert _input(name, args).support() == pytest.approx(want, rel=8 * np.finfo(float).eps)
    if name == "truncnormal":
        parent = stats.norm(args["mean"], args["sd"])
        tail = args["low"] > args["mean"]  # the survival-function branch keeps the digits
        want = (
            parent.sf(args["low"]) - parent.sf(args["high"])
            if tail
            else parent.cdf(args["high"]) - parent.cdf(args["low"])
        )
        assert truncated_mass(args) == pytest.approx(want, rel=1e-13)


@pytest.mark.parametrize(("name", "args", "ref"), CASES, ids=IDS)
def test_ppf_matches_scipy(name, args, ref):
    u = np.array([1e-9, 1e-4, 0.01, 0.2, 0.5, 0.77, 0.99, 1 - 1e-6])
    got = ppf(name, args, u)
    np.testing.assert_allclose(got, ref.ppf(u), rtol=1e-8, atol=1e-12 * abs(ref.mean()) + 1e-12)
    assert np.all(np.diff(got) >= 0)  # monotone


@pytest.mark.parametrize(("name", "args", "ref"), CASES, ids=IDS)
def test_sample_moments_within_standard_error(name, args, ref):
    """ppf of 2e5 MC uniforms: mean and variance within 5 standard errors of the truth."""
    n = 200_000
    x = ppf(name, args, unit_samples("mc", 1, 11, 0, n, n)[:, 0])
    vp = _input(name, args)
    mean, var = vp.mean(), vp.variance()
    mu4 = ref.moment(4) - 4 * ref.moment(3) * mean + 6 * ref.moment(2) * mean**2 - 3 * mean**4
    se_mean = math.sqrt(var / n)
    se_var = math.sqrt((mu4 - var**2) / n)
    assert abs(x.mean() - mean) < 5 * se_mean
    assert abs(x.var(ddof=1) - var) < 5 * se_var
    lo, hi = vp.support()
    assert x.min() >= lo and x.max() <= hi


def test_mc_uniform_moments_and_independence():
    n, d = 100_000, 4
    u = unit_samples("mc", d, 2016, 0, n, n)
    assert u.shape == (n, d) and u.min() > 0 and u.max() < 1
    se_mean, se_var = math.sqrt(1 / 12 / n), math.sqrt((1 / 80 - 1 / 144) / n)
    assert np.all(np.abs(u.mean(0) - 0.5) < 5 * se_mean)
    assert np.all(np.abs(u.var(0) - 1 / 12) < 5 * se_var)
    corr = np.corrcoef(u.T)[np.triu_indices(d, 1)]
    assert np.all(np.abs(corr) < 5 / math.sqrt(n))
    for j in range(d):  # fixed seed, so deterministic; a poor hash fails this
        assert stats.kstest(u[:, j], "uniform").pvalue > 1e-3


@pytest.mark.parametrize("n", [1, 2, 3, 17, 1000, 1237, 4097])
def test_permutation_is_a_bijection(n):
    idx = np.arange(n, dtype=np.uint64)
    image = permutation(5, 9, n, idx)
    assert sorted(image.tolist()) == list(range(n))


@pytest.mark.parametrize("n", [1000, 1237])
def test_lhs_one_point_per_stratum_per_dimension(n):
    d = 5
    u = np.concatenate([unit_samples("lhs", d, 3, a, min(a + 300, n), n) for a in range(0, n, 300)])
    assert u.min() > 0 and u.max() < 1
    strata = np.floor(u * n).astype(int)
    for j in range(d):
        assert np.array_equal(np.sort(strata[:, j]), np.arange(n))
    # dimensions are permuted independently (not the same permutation twice)
    assert not np.array_equal(strata[:, 0], strata[:, 1])


def test_sobol_dyadic_balance_for_power_of_two():
    m = 10
    n, d = 2**m, 6
    u = unit_samples("sobol", d, 2016, 0, n, n)
    assert u.min() > 0 and u.max() < 1
    for j in range(d):  # every 1-D dyadic interval holds exactly its share
        for k in range(1, m + 1):
            counts = np.bincount(np.floor(u[:, j] * 2**k).astype(int), minlength=2**k)
            assert np.all(counts == n // 2**k), (j, k)
    for a in range(m + 1):  # dims 0 and 1 form a (0, m, 2)-net: boxes 2^-a x 2^-(m-a)
        cells = np.floor(u[:, 0] * 2**a).astype(int) * 2 ** (m - a) + np.floor(
            u[:, 1] * 2 ** (m - a)
        ).astype(int)
        assert np.array_equal(np.sort(cells), np.arange(n)), a


def test_sobol_points_do_not_depend_on_n_total_but_lhs_do():
    a = unit_samples("sobol", 3, 1, 0, 100, 100)
    b = unit_samples("sobol", 3, 1, 0, 100, 4096)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(unit_samples("lhs", 3, 1, 0, 100, 100),
                              unit_samples("lhs", 3, 1, 0, 100, 4096))  # fmt: skip


@pytest.mark.parametrize("design", sampling.DESIGNS)
def test_seed_changes_points(design):
    a = unit_samples(design, 2, 1, 0, 64, 64)
    b = unit_samples(design, 2, 2, 0, 64, 64)
    assert not np.allclose(a, b)


def _chunked(study, size, order=None):
    starts = list(range(0, study.n_samples, size))
    if order is not None:
        starts = [starts[i] for i in order(len(starts))]
    parts = {a: study.sample_inputs(a, min(a + size, study.n_samples)) for a in starts}
    return {
        name: np.concatenate([parts[a][name] for a in sorted(parts)]) for name in study.varied_names
    }


@pytest.mark.parametrize("design", sampling.DESIGNS)
def test_same_values_for_any_chunking_and_order(design):
    study = default_study().replace(design=design, n_samples=10_000)
    whole = study.sample_inputs(0, study.n_samples)
    by_1000 = _chunked(study, 1000)
    by_4096 = _chunked(study, 4096)
    rng = np.random.default_rng(0)
    shuffled = _chunked(study, 1000, order=lambda k: rng.permutation(k))
    backwards = _chunked(study, 4096, order=lambda k: range(k - 1, -1, -1))
    for name in study.varied_names:
        for other in (by_1000, by_4096, shuffled, backwards):
            np.testing.assert_array_equal(other[name], whole[name])
    # and the values are those of the distributions: uniform within its bounds
    for vp in study.varied:
        lo, hi = vp.support()
        assert lo <= whole[vp.name].min() and whole[vp.name].max() <= hi


def test_sample_inputs_apply_each_distribution():
    text = """
[study]
design = "mc"
n_samples = 50000
[vary.m_dv]
distribution = "lognormal"
sigma = 0.1
[vary.K_t]
distribution = "truncnormal"
relative = true
sd = 0.05
low = -0.1
high = 0.2
"""
    study = parse_study_text(text, source="inline")
    x = study.sample_inputs(0, study.n_samples)
    for vp in study.varied:
        se = math.sqrt(vp.variance() / study.n_samples)
        assert abs(x[vp.name].mean() - vp.mean()) < 5 * se


def test_bad_ranges_are_refused():
    with pytest.raises(ValueError, match="start <= stop"):
        unit_samples("mc", 2, 0, 10, 5, 20)
    with pytest.raises(ValueError, match="n_total"):
        unit_samples("lhs", 2, 0, 0, 30, 20)
    with pytest.raises(ValueError, match="unknown design"):
        unit_samples("halton", 2, 0, 0, 5, 20)


def test_design_notes_flag_non_power_of_two_sobol():
    assert sampling.design_notes("sobol", 20000)
    assert "16384" in sampling.design_notes("sobol", 20000)[0]
    assert sampling.design_notes("sobol", 16384) == ()
    assert sampling.design_notes("lhs", 20000) == ()


def test_sobol_is_scipys_scrambled_sequence():
    """Independent reference: scipy's own engine with the same seeding, drawn in one go."""
    from scipy.stats import qmc

    d, seed, n = 4, 99, 3000
    rng = np.random.default_rng(np.random.SeedSequence([seed, sampling._STREAM_SOBOL, d]))
    ref = qmc.Sobol(d, scramble=True, bits=sampling.SOBOL_BITS, rng=rng)
    with pytest.warns(UserWarning, match="power of 2"):
        expected = ref.random(n) + 2.0 ** -(sampling.SOBOL_BITS + 1)
    np.testing.assert_array_equal(unit_samples("sobol", d, seed, 0, n, n), expected)
    np.testing.assert_array_equal(
        unit_samples("sobol", d, seed, 1234, 2000, n), expected[1234:2000]
    )


@pytest.mark.parametrize("design", ["mc", "lhs"])
def test_cost_is_per_chunk_not_per_study(design):
    """A chunk of a 10**12-point study: anything O(n_total) would not finish (or fit)."""
    n_total = 10**12
    u = unit_samples(design, 3, 4, n_total - 500, n_total, n_total)
    assert u.shape == (500, 3) and u.min() > 0 and u.max() < 1
    if design == "lhs":  # distinct strata among these 500 of 10**12
        strata = np.floor(u[:, 0] * n_total)
        assert len(np.unique(strata)) == 500


def test_threads_asking_at_once_get_the_serial_values():
    from concurrent.futures import ThreadPoolExecutor

    study = default_study().replace(n_samples=8192)
    starts = list(range(0, study.n_samples, 512))
    serial = {a: study.sample_inputs(a, a + 512) for a in starts}
    with ThreadPoolExecutor(4) as pool:
        futures = {a: pool.submit(study.sample_inputs, a, a + 512) for a in starts[::-1]}
        got = {a: f.result() for a, f in futures.items()}
    for a in starts:
        for name in study.varied_names:
            np.testing.assert_array_equal(got[a][name], serial[a][name])
