"""Rare-event methods on an analytic limit state with two separated failure regions.

g(u) = min(b1 - u1, b2 - u2) in 4 standard-normal dimensions, b2 = b1 + 0.3: failure is the
union of two half-spaces at 90 degrees, P = Phi(-b1) + Phi(-b2) - Phi(-b1) Phi(-b2) exactly,
the second region holding about a fifth of it (as the default study's second region does).
Coverage: the 95 % interval must cover the truth in >= 90 % of 50 seeds (binomially, a method
whose interval truly covers 95 % passes with probability 0.96, one at 80 % with 0.05).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from closed_forms import parabola_exact
from scipy import integrate, optimize, special, stats

from jaxvib.estimators.reliability.form import (
    SINGLE_POINT_WARNING,
    form_ihlrf,
    importance_sampling,
)
from jaxvib.estimators.reliability.nais import nais
from jaxvib.estimators.reliability.regions import failure_regions
from jaxvib.estimators.reliability.series import bivariate_tail, multi_start_form
from jaxvib.estimators.reliability.sorm import breitung, jax_hessian, sorm, tvedt
from jaxvib.estimators.reliability.subset import subset_simulation

DIM, GAP = 4, 0.3
SEEDS = range(1000, 1050)
LEVELS = (1e-2, 1e-4, 1e-6)


def _truth(b1):
    q1, q2 = special.ndtr(-b1), special.ndtr(-(b1 + GAP))
    return q1 + q2 - q1 * q2


def two_regions(p):
    """(g values, FORM limit state, b1, b2, exact P) with P = p."""
    b1 = optimize.brentq(lambda b: _truth(b) - p, 0.0, 10.0, xtol=1e-14)
    b2 = b1 + GAP

    def values(u):
        u = np.atleast_2d(u)
        return np.minimum(b1 - u[:, 0], b2 - u[:, 1])

    def limit_state(u):
        u = np.atleast_2d(u)
        first = b1 - u[:, 0] <= b2 - u[:, 1]
        grad = np.zeros_like(u)
        grad[first, 0], grad[~first, 1] = -1.0, -1.0
        return values(u), grad, np.ones(len(u), dtype=bool)

    return values, limit_state, b1, b2, _truth(b1)


def _covered(results, p):
    return sum(r.ci[0] <= p <= r.ci[1] for r in results)


@pytest.mark.parametrize("p", LEVELS)
def test_nais_interval_covers_both_regions(p):
    """100 seeds (NAIS is cheap here): a 95 % interval covers >= 90 with probability 0.99,
    one at 85 % with 0.07."""
    g, _, b1, b2, exact = two_regions(p)
    runs = [nais(g, DIM, seed=s) for s in range(1000, 1100)]
    assert _covered(runs, exact) >= 90
    assert all(r.converged and r.regions_found == 2 for r in runs)
    # the first region's share of P: P(u1 >= b1) less half the corner both regions share
    q1, q2 = special.ndtr(-b1), special.ndtr(-b2)
    share = (q1 - q1 * q2 / 2) / exact
    shares = np.array([r.regions[0].share for r in runs])
    # the seeds' spread bounds the mean's noise; the corner both regions share (q1 q2 / P)
    # goes to either region by direction, so its half is the share's own ambiguity
    noise = 4 * shares.std(ddof=1) / math.sqrt(len(runs))
    assert abs(shares.mean() - share) <= noise + q1 * q2 / (2 * exact)


@pytest.mark.parametrize("p", LEVELS)
def test_subset_au_beck_interval_covers_both_regions(p):
    """Au and Beck's c.o.v. leaves out the levels' correlation: over 200 other seeds its
    interval covered 94 %, 93 % and 89 % at 1e-2, 1e-4, 1e-6, so at 1e-6 this is near the edge
    (46 of these 50). The bound for fully correlated levels always covers, and is wider."""
    g, _, _, _, exact = two_regions(p)
    runs = [subset_simulation(g, DIM, seed=s) for s in SEEDS]
    assert _covered(runs, exact) >= 45
    assert sum(r.ci_bound[0] <= exact <= r.ci_bound[1] for r in runs) >= 45
    assert all(r.cov_bound >= r.cov for r in runs)
    # at 1e-6 a few runs' last level holds failure points of the first region only
    assert sum(r.regions_found == 2 for r in runs) >= (45 if p > 1e-6 else 40)
    assert all(r.converged and r.solver_calls < 6500 for r in runs)


def test_subset_with_modified_metropolis_runs_and_reports_its_kernel():
    g, _, _, _, exact = two_regions(1e-2)
    r = subset_simulation(g, DIM, seed=1, sampler="mma")
    assert r.sampler == "mma" and r.converged
    assert r.ci_bound[0] <= exact <= r.ci_bound[1]
    assert r.to_frame().loc[0, "method"] == "subset"


@pytest.mark.parametrize("p", LEVELS)
def test_multi_start_form_finds_both_points_and_the_exact_union(p):
    _, ls, b1, b2, exact = two_regions(p)
    res = multi_start_form(ls, DIM)
    assert res.regions_found == 2 and not res.warnings
    np.testing.assert_allclose([f.beta for f in res.points], [b1, b2], rtol=1e-12)
    # orthogonal planes: the linearised union is the failure set, P_12 = Phi(-b1) Phi(-b2)
    assert res.pair_tails[0, 1] == pytest.approx(special.ndtr(-b1) * special.ndtr(-b2), rel=1e-8)
    assert res.p == pytest.approx(exact, rel=1e-8)
    assert res.bounds[0] <= exact * (1 + 1e-8) and exact <= res.bounds[1] * (1 + 1e-8)
    assert res.simple_bounds[0] < exact <= res.simple_bounds[1]


def test_single_point_methods_miss_the_second_region_and_say_so():
    _, ls, b1, _, exact = two_regions(1e-4)
    form = form_ihlrf(ls, DIM)
    assert form.regions_found == 1 and form.warnings == (SINGLE_POINT_WARNING,)
    assert form.p == pytest.approx(special.ndtr(-b1), rel=1e-12) and form.p < 0.85 * exact
    runs = [importance_sampling(ls, form.u_star, 2000, seed=s) for s in SEEDS]
    assert _covered(runs, exact) < 45  # the confident wrong answer of the issue
    assert all(r.regions_found == 1 and SINGLE_POINT_WARNING in r.warnings for r in runs)


def test_bivariate_tail_against_scipy_where_scipy_is_accurate():
    b1, b2, rho = 1.0, 1.5, 0.4
    ref = stats.multivariate_normal([0, 0], [[1, rho], [rho, 1]]).cdf([-b1, -b2])
    # scipy's Genz integration is good to its default abseps 1e-5 here
    assert bivariate_tail(b1, b2, rho) == pytest.approx(ref, abs=2e-5)


def test_regions_of_two_clouds_and_of_one():
    rng = np.random.default_rng(0)
    a = rng.standard_normal((300, 4)) * 0.5 + [4, 0, 0, 0]
    b = rng.standard_normal((100, 4)) * 0.5 + [0, 4, 0, 0]
    two = failure_regions(np.vstack([a, b]))
    assert [r.n for r in two] == [300, 100] and two[0].share == pytest.approx(0.75)
    assert len(failure_regions(a)) == 1


def test_sampling_methods_refuse_bad_settings_before_any_call():
    def g(u):
        raise AssertionError("no call expected")

    with pytest.raises(ValueError, match="p0"):
        subset_simulation(g, 2, n=1000, p0=0.6)
    with pytest.raises(ValueError, match="sampler"):
        subset_simulation(g, 2, sampler="gibbs")
    with pytest.raises(ValueError, match="rho"):
        nais(g, 2, rho=0.7)


def test_subset_stops_and_says_so_where_most_solves_fail():
    g0, _, _, _, _ = two_regions(1e-2)

    def g(u):  # 19 of every 20 points fail: no level holds n p0 solved points
        v = g0(u)
        v[np.arange(len(v)) % 20 != 0] = np.nan
        return v

    r = subset_simulation(g, DIM, seed=2)
    assert not r.converged and math.isnan(r.p) and math.isnan(r.ci[0])
    assert r.n_failed == 950 and "fewer than 100" in r.warnings[0]


def test_failed_points_are_counted_and_left_out():
    g0, _, _, _, exact = two_regions(1e-2)

    def g(u):  # every 50th point "fails to solve"
        v = g0(u)
        v[::50] = np.nan
        return v

    r = subset_simulation(g, DIM, seed=3)
    assert r.n_failed > 0 and r.converged and np.isfinite(r.p)
    s = nais(g, DIM, seed=3)
    assert s.n_failed > 0 and np.isfinite(s.p)


B0, K = 3.0, 0.25


def test_sorm_exact_curvature_by_autodiff_on_a_parabola():
    import jax.numpy as jnp

    def scalar(u):
        return B0 - u[0] + K * u[1] ** 2 + 0.0 * jnp.sum(u)

    def ls(u):
        u = np.atleast_2d(u)
        grad = np.column_stack([-np.ones(len(u)), 2 * K * u[:, 1], np.zeros(len(u))])
        return B0 - u[:, 0] + K * u[:, 1] ** 2, grad, np.ones(len(u), dtype=bool)

    form = form_ihlrf(ls, 3)
    hess = jax_hessian(scalar)(form.u_star)
    res = sorm(form, ls(form.u_star)[1][0], hess)
    eps = np.finfo(float).eps
    np.testing.assert_allclose(res.curvatures, [0.0, 2 * K], atol=16 * eps)
    closed = special.ndtr(-B0) / math.sqrt(1 + 2 * K * B0)
    assert res.p_breitung == pytest.approx(closed, rel=64 * eps)
    exact = parabola_exact(B0, K)
    # curvature moves the estimate towards the truth, Tvedt's three terms closer than one
    assert abs(res.p_tvedt - exact) < abs(res.p_breitung - exact) < abs(form.p - exact)


def test_breitung_is_asymptotic_and_tvedt_is_exact_when_flat():
    errors = [abs(breitung(b, [2 * K]) / parabola_exact(b, K) - 1) for b in (2.0, 4.0, 8.0)]
    assert errors[0] > errors[1] > errors[2]
    assert tvedt(3.0, np.zeros(3)) == pytest.approx(special.ndtr(-3.0), rel=1e-15)
    assert math.isnan(breitung(3.0, [-0.5]))  # 1 + beta kappa < 0: no paraboloid integral


RIDGE_K, RIDGE_DIM = 0.15, 6


def ridge(p):
    """(g, exact P) of the curved limit state g = b - u1 - k u2^2 (d = 6) with P = p:
    P = E[Phi(k U2^2 - b)], one quadrature."""

    def p_of(b):
        def f(t):
            return stats.norm.pdf(t) * special.ndtr(RIDGE_K * t * t - b)

        return integrate.quad(f, -np.inf, np.inf, epsabs=0.0, epsrel=1e-12)[0]

    b = optimize.brentq(lambda b: p_of(b) - p, 0.0, 10.0, xtol=1e-14)
    return (lambda u: b - u[:, 0] - RIDGE_K * u[:, 1] ** 2), p_of(b)


def test_nais_on_a_curved_limit_state_a_few_seeds():
    """The 100-seed check is experiments/reliability (ridge rows of TABLE.md): with
    Silverman's bandwidth NAIS's interval under-covered this ridge, with the widened kernels
    it covers at the nominal rate. Here 10 seeds: a 95 % interval covers >= 9 of 10 with
    probability 0.91 (one at 85 % with 0.54), and the mean ratio stays within 4 s.e. of 1."""
    g, exact = ridge(1e-4)
    runs = [nais(g, RIDGE_DIM, seed=s) for s in range(10)]
    assert _covered(runs, exact) >= 9
    ratio = np.array([r.p / exact for r in runs])
    assert abs(ratio.mean() - 1.0) <= 4 * ratio.std(ddof=1) / math.sqrt(ratio.size)
    assert all(r.converged for r in runs)


def test_every_method_frames_its_result_in_its_published_columns():
    """The one-row frames (written once in ``results``) keep each method's columns, in order,
    and carry the result's own numbers; the sampling methods' regions tables one row each."""
    g, ls, _, _, _ = two_regions(1e-2)
    form = form_ihlrf(ls, DIM)
    frames = {
        "form": (form, ["method", "beta", "p", "solver_calls", "converged", "regions_found"]),
        "is": (
            importance_sampling(ls, form.u_star, 500, seed=3),
            ["method", "p", "ci_lo", "ci_hi", "cov", "solver_calls", "n_failed", "regions_found"],
        ),
        "subset": (
            subset_simulation(g, DIM, n=500, seed=3),
            ["method", "p", "ci_lo", "ci_hi", "cov", "ci_bound_lo", "ci_bound_hi",
             "solver_calls", "n_failed", "levels", "regions_found", "converged"],
        ),
        "nais": (
            nais(g, DIM, n=500, n_final=500, seed=3),
            ["method", "p", "ci_lo", "ci_hi", "cov", "solver_calls", "n_failed", "levels", "ess",
             "regions_found", "converged"],
        ),
    }  # fmt: skip
    for method, (result, columns) in frames.items():
        frame = result.to_frame()
        assert list(frame.columns) == columns and len(frame) == 1, method
        row = frame.iloc[0]
        assert row["method"] == method and row["p"] == result.p, method
        assert row["regions_found"] == result.regions_found, method
        if "ci_lo" in columns:
            assert (row["ci_lo"], row["ci_hi"], row["cov"]) == (*result.ci, result.cov), method
    for method in ("subset", "nais"):
        result = frames[method][0]
        assert len(result.regions_frame()) == result.regions_found >= 1, method
