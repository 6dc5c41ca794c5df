"""Robust design (jaxvib.analysis.robust) against closed-form SAA optima on a 1-DOF model.

The tiny model's lowest frequency is f = g(d, t) = C - (d - 1)^2 + d t (its stiffness is chosen
so), with design d and tolerance t ~ N(0, SD). For d > 0 every sample statistic below is an
exact quadratic in d, so the SAA optimum is closed form in the sample moments of t, and
d - d* = S'(d) / 2 exactly: the test's tolerance is the reported final gradient.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import optimize, special, stats

from jaxvib.analysis.robust import (
    DesignVariable,
    RobustProblem,
    Statistic,
    harrell_davis_weights,
    optimise,
    statistic_value,
    tolerance_rows,
)
from jaxvib.models.base import Model
from jaxvib.study import VariedParameter

C, SD, D0 = 10.0, 0.5, 1.8


def _kinetic(qd, p, formulation):
    return jnp.stack([0.5 * p["m"] * qd[0] ** 2, 0.5 * p["m"] * qd[1] ** 2])


def _potential(q, p):  # mode 1: f = g; mode 2 (decoupled): 100 Hz, never the lowest
    g = p["c"] - (p["d"] - 1.0) ** 2 + p["d"] * p["t"]
    return 0.5 * (2 * jnp.pi) ** 2 * p["m"] * (g**2 * q[0] ** 2 + 100.0**2 * q[1] ** 2)


TINY = Model(
    name="tiny", dof_names=("y", "z"), dof_labels=("y hop", "z hop"), bodies=("b", "c"),
    body_labels=("b", "c"), body_of_dof=("b", "c"), formulations=("one",),
    kinetic_terms=_kinetic, potential=_potential, reference_file="",
)  # fmt: skip


def _problem(n_design="sobol"):
    tol = VariedParameter("t", {"t": 0.0}, "normal", {"mean": 0.0, "sd": SD})
    return RobustProblem(
        model=TINY, formulation="one", rule="lowest",
        nominal={"m": 2.0, "c": C, "d": D0, "t": 0.0},
        design=(DesignVariable("d", {"d": 0.0}, 0.2, 2.0, D0),), tolerances=(tol,),
        sample_design=n_design, seed=7,
    )  # fmt: skip


def _g(d, t):
    return C - (d - 1.0) ** 2 + d * t


N = 256


@pytest.fixture(scope="module")
def t_rows():
    return tolerance_rows(_problem(), N, design="sobol", seed=7)["t"]


@pytest.mark.parametrize(
    "stat, closed",
    [
        (Statistic("mean"), lambda t: 1 + t.mean() / 2),
        (Statistic("mean-ksd", k=2.0), lambda t: 1 + (t.mean() - 2.0 * t.std(ddof=1)) / 2),
        (
            Statistic("quantile", q=0.05),
            lambda t: 1 + harrell_davis_weights(len(t), 0.05) @ np.sort(t) / 2,
        ),
    ],
)
def test_closed_form_saa_optimum(stat, closed, t_rows):
    res = optimise(_problem(), stat, n=N, n_verify=0, tol=1e-15)
    d, d_star, g = res.optimum["d"], closed(t_rows), res.gradient["d"]
    # S is exactly quadratic with S'' = -2, so d - d* = S'(d)/2 up to rounding of S'.
    assert abs((d - d_star) - g / 2) < 1e-9
    assert abs(d - d_star) < 1e-5
    assert res.saa_optimum >= res.saa_start
    assert not res.active_bounds


def test_prob_below_matches_independent_saa_minimiser(t_rows):
    below = 9.5  # population optimum d* = sqrt(1 + below - C)
    stat = Statistic("prob-below", below=below)
    res = optimise(_problem(), stat, n=N, n_verify=0, tol=1e-15)
    h = res.bandwidth

    def smoothed(d):  # the same SAA objective in numpy, from the closed-form f
        return special.expit((below - _g(d, t_rows)) / h).mean()

    ref = optimize.minimize_scalar(smoothed, bounds=(0.2, 2.0), method="bounded",
                                   options={"xatol": 1e-10})  # fmt: skip
    # |d - d_ref| from the final gradient over the reference curvature (central differences).
    e = 1e-4
    curv = (smoothed(ref.x + e) - 2 * smoothed(ref.x) + smoothed(ref.x - e)) / e**2
    assert curv > 0
    assert abs(res.optimum["d"] - ref.x) <= abs(res.gradient["d"]) / curv + 1e-6
    assert res.saa_optimum < res.saa_start
    # the smoothed SAA optimum is near the population one (bandwidth and sampling error)
    assert abs(res.optimum["d"] - np.sqrt(1 + below - C)) < 0.1


def test_statistic_gradients_match_finite_differences():
    rng = np.random.default_rng(1)
    t = rng.normal(0, SD, 300)
    for stat in (Statistic("mean"), Statistic("mean-ksd", k=1.5), Statistic("quantile", q=0.1),
                 Statistic("prob-below", below=9.8)):  # fmt: skip
        d, e = 1.3, 1e-6

        def s_of(dd, stat=stat):
            return statistic_value(stat, _g(dd, t), None, 0.2)[0]

        grad = statistic_value(stat, _g(d, t), (t - 2 * (d - 1))[:, None], 0.2)[1][0]
        fd = (s_of(d + e) - s_of(d - e)) / (2 * e)
        fd2 = (s_of(d + 2 * e) - s_of(d - 2 * e)) / (4 * e)
        assert abs(grad - fd) <= 10 * abs(fd - fd2) + 1e-8 * (1 + abs(fd))


def test_active_bound_and_fresh_verification():
    """Mean with the upper bound below d* = 1: optimum on the bound; verified improvement's
    CI (fresh MC rows, other seed) holds the population improvement (d0-1)^2 - (d1-1)^2."""
    pr = _problem()
    pr = RobustProblem(**{**pr.__dict__,
                          "design": (DesignVariable("d", {"d": 0.0}, 0.2, 0.7, 0.3),)})  # fmt: skip
    res = optimise(pr, Statistic("mean"), n=N, n_verify=4000, confidence=0.999, tol=1e-15)
    assert res.active_bounds == {"d": "high"}
    assert res.optimum["d"] == pytest.approx(0.7, abs=1e-12)
    v = res.verification
    true = (0.3 - 1) ** 2 - (0.7 - 1) ** 2
    assert v.ci[0] <= true <= v.ci[1]
    assert v.seed != pr.seed and v.improvement > 0
    # the paired CI is much tighter than the unpaired sd would give
    assert v.ci[1] - v.ci[0] < 4 * stats.norm.ppf(0.9995) * 0.4 * SD / np.sqrt(4000)
    assert [h.iteration for h in res.history] == list(range(len(res.history)))
