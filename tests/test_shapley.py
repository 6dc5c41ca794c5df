"""Shapley effects (Song-Nelson-Staum random permutations, Gaussian-copula conditionals) against
the closed form of a linear Gaussian model with correlated inputs (Iooss and Prieur 2019)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from jaxvib.analysis.shapley import study_shapley
from jaxvib.estimators.shapley import (
    conditional_normal,
    linear_gaussian_shapley,
    shapley_design,
    shapley_effects,
)

SD = np.array([1.0, 1.0, 2.0])
RHO = 0.6
R = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, RHO], [0.0, RHO, 1.0]])


def iooss_prieur(sd=SD, rho=RHO):
    """Y = X1 + X2 + X3, X1 independent of (X2, X3) with correlation rho (Iooss and Prieur
    2019, sec. 3.1): the closed-form Shapley effects."""
    s1, s2, s3 = sd
    var = s1**2 + s2**2 + s3**2 + 2 * rho * s2 * s3
    sh2 = s2**2 + rho * s2 * s3 + rho**2 * (s3**2 - s2**2) / 2
    sh3 = s3**2 + rho * s2 * s3 + rho**2 * (s2**2 - s3**2) / 2
    return np.array([s1**2, sh2, sh3]) / var


def linear_run(seed, n_permutations=500, n_var=1000):
    design = shapley_design(
        lambda z: z * SD,
        R,
        names=("x1", "x2", "x3"),
        n_permutations=n_permutations,
        n_var=n_var,
        seed=seed,
    )
    return shapley_effects(design, design.points.sum(axis=1)), design


def test_subset_enumeration_is_the_closed_form():
    cov = R * np.outer(SD, SD)
    np.testing.assert_allclose(
        linear_gaussian_shapley(np.ones(3), cov), iooss_prieur(), rtol=0, atol=1e-14
    )
    # independent inputs: the Shapley effect of a linear model is its variance share
    np.testing.assert_allclose(
        linear_gaussian_shapley(np.array([1.0, 2.0]), np.eye(2)), [0.2, 0.8], atol=1e-15
    )


def test_conditional_normal_is_the_gaussian_conditional():
    a, lc = conditional_normal(R, given=[1])
    # z0, z2 | z1: mean (0, rho z1), covariance diag(1, 1 - rho^2)
    np.testing.assert_allclose(a, [[0.0], [RHO]], atol=1e-15)
    np.testing.assert_allclose(lc @ lc.T, np.diag([1.0, 1.0 - RHO**2]), atol=1e-15)


def test_ci_covers_the_closed_form_in_most_seeds():
    exact = iooss_prieur()
    seeds = 50
    covered = np.zeros(3, dtype=int)
    for seed in range(seeds):
        res, design = linear_run(seed)
        covered += (res.ci[:, 0] <= exact) & (exact <= res.ci[:, 1])
        assert res.effects.sum() == pytest.approx(1.0, abs=1e-12)  # efficiency
        assert res.n_evaluations == 1000 + 500 * 2 * 3 == design.points.shape[0]
    # a correct 95 % interval covers in Binomial(50, 0.95) seeds: below its 0.1 % quantile
    # the interval (or the estimator) is wrong
    assert np.all(covered >= stats.binom.ppf(0.001, seeds, 0.95)), covered


def test_large_run_is_inside_its_own_interval():
    exact = iooss_prieur()
    res, _ = linear_run(123, n_permutations=8000, n_var=16000)
    # 4 standard errors: a correct estimator misses with probability 6e-5 per input
    assert np.all(np.abs(res.effects - exact) <= 4.0 * res.se), (res.effects, res.se, exact)
    assert res.max_halfwidth < 0.02
    frame = res.to_frame()
    assert list(frame["parameter"]) == ["x1", "x2", "x3"]
    assert frame["shapley"].to_numpy() == pytest.approx(res.effects)


def test_failed_designs_drop_their_permutation():
    res, design = linear_run(4, n_permutations=50, n_var=100)
    y = design.points.sum(axis=1)
    y[3] = np.nan  # a variance draw
    y[100 + 2 * 3 + 1] = np.nan  # permutation 1 (each has (d - 1) N_o N_i = 6 points)
    bad = shapley_effects(design, y)
    assert bad.n_permutations == 49 and bad.n_permutations_dropped == 1
    assert bad.n_var_dropped == 1
    with pytest.raises(ValueError, match="expected 400 outputs"):
        shapley_effects(design, y[:-1])


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"n_permutations": 0}, "n_permutations must be an integer >= 1"),
        ({"n_inner": 1}, "n_inner must be an integer >= 2"),
        ({"correlation": np.eye(2)}, r"correlation has shape \(2, 2\)"),
        ({"correlation": np.array([[1, 2, 0], [2, 1, 0], [0, 0, 1.0]])}, "not positive"),
    ],
)
def test_bad_arguments_are_refused(kw, match):
    args = dict(names=("a", "b", "c"), n_permutations=10, n_var=10, correlation=R)
    args.update(kw)
    corr = args.pop("correlation")
    with pytest.raises(ValueError, match=match):
        shapley_design(lambda z: z, corr, **args)


CORRELATED = """
[study]
model = "howitzer"
design = "mc"
n_samples = 64
seed = 5
[vary.K_t]
distribution = "truncnormal"
mean = 2.5e5
sd = 1.0e4
low = 1.5e5
high = 3.5e5
[vary.m_t]
distribution = "truncnormal"
mean = 95.8
sd = 1.0
low = 85.8
high = 105.8
[vary.K_S]
same = ["K_SM", "K_SB"]
distribution = "truncnormal"
mean = 9000.0
sd = 500.0
low = 4000.0
high = 14000.0
[correlation]
"m_t,K_S" = 0.6
"""
# Hz per unit: sd-scaled slopes 1, 1, 2 as SD above; the normals truncated at 10 sd differ from
# normals by a mass of 1.5e-23, far below the estimator's error
BETA = np.array([1e-4, 1.0, 4e-3])


class LinearEvaluator:
    """f = BETA . x: the linear Gaussian model through the study's inputs; mixed (6) where
    m_t > 97.5 (kept by default, its number is valid)."""

    def __call__(self, inputs):
        x = np.column_stack([inputs[n] for n in ("K_t", "m_t", "K_S")])
        status = np.where(x[:, 1] > 97.5, 6, 0).astype(np.int8)
        return {"mlrf_hz": x @ BETA, "status": status}


def test_study_driver_on_a_correlated_study():
    from jaxvib.study import parse_study_text

    study = parse_study_text(CORRELATED, source="corr.toml")
    res = study_shapley(study, n_permutations=2000, n_var=4000, evaluator=LinearEvaluator())
    r = res.result
    exact = iooss_prieur()
    assert np.all(np.abs(r.effects - exact) <= 4.0 * r.se), (r.effects, r.se, exact)
    assert res.correlated and res.n_mixed > 0 and res.n_failed == 0
    meta = res.metadata()
    assert meta["n_evaluations"] == str(4000 + 2000 * 2 * 3) and meta["keep_mixed"] == "true"
    assert list(res.to_frame()["distribution"]) == ["truncnormal"] * 3
    dropped = study_shapley(
        study, n_permutations=200, n_var=400, evaluator=LinearEvaluator(), keep_mixed=False
    )
    assert dropped.n_failed == dropped.n_mixed > 0
    assert dropped.result.n_permutations_dropped > 0


def test_target_halfwidth_doubles_the_permutations_until_every_interval_is_narrow():
    from jaxvib.report.shapley import shapley_json, shapley_lines
    from jaxvib.study import parse_study_text

    study = parse_study_text(CORRELATED, source="corr.toml")
    ev = LinearEvaluator()
    res = study_shapley(study, n_permutations=100, n_var=2000, target_halfwidth=0.05,
                        evaluator=ev)  # fmt: skip
    m = [s[0] for s in res.steps]
    assert m[0] == 100 and all(b == 2 * a for a, b in zip(m, m[1:], strict=False)), m
    assert res.converged and res.steps[-1][1] == res.result.max_halfwidth < 0.05
    assert all(h >= 0.05 for _, h in res.steps[:-1]) and len(m) >= 2
    # the grown run estimates the closed form as a fixed-size run does
    r = res.result
    assert np.all(np.abs(r.effects - iooss_prieur()) <= 4.0 * r.se)
    assert r.n_evaluations == 2000 + m[-1] * 2 * 3  # one variance sample, no point twice
    text = "\n".join(shapley_lines(res))
    assert "target half-width 0.05: reached" in text
    capped = study_shapley(study, n_permutations=20, n_var=200, target_halfwidth=1e-4,
                           max_permutations=80, evaluator=ev)  # fmt: skip
    assert not capped.converged and [s[0] for s in capped.steps] == [20, 40, 80]
    assert "NOT reached" in "\n".join(shapley_lines(capped))
    assert shapley_json(capped, {})["convergence"][-1]["permutations"] == 80


def test_an_interval_at_or_below_zero_gets_a_note():
    from jaxvib.study import parse_study_text

    class TinyThird(LinearEvaluator):  # K_S (and its partner m_t) nearly inert: noise only
        def __call__(self, inputs):
            out = super().__call__(inputs)
            x = np.column_stack([inputs[n] for n in ("K_t", "m_t", "K_S")])
            return {**out, "mlrf_hz": x @ np.array([1e-4, 1e-4, 1e-7])}

    study = parse_study_text(CORRELATED, source="corr.toml")
    res = study_shapley(study, n_permutations=50, n_var=200, evaluator=TinyThird())
    notes = res.notes()
    low = [n for n, (lo, _) in zip(res.result.names, res.result.ci, strict=True) if lo <= 0]
    assert low and [n.split(":")[0] for n in notes] == low
    assert all("not told from 0" in n for n in notes)
