"""Sobol indices (Saltelli 2010 first order, Jansen total order) against closed forms and SALib."""

from __future__ import annotations

import numpy as np
import pytest
from studies import K_T_NEAR, M_T

from jaxvib.analysis.saltelli import adaptive_sobol, saltelli_unit
from jaxvib.analysis.study_sensitivity import study_sensitivity
from jaxvib.estimators.sobol import (
    ba_design,
    saltelli_design,
    sobol_indices,
    split_outputs,
    split_outputs_second_order,
    stack_design,
)
from jaxvib.evaluate import EvaluatedRows

PI = np.pi


def ishigami(x, a=7.0, b=0.1):
    return np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])


def uniform_ppf(low, high):
    return lambda u: low + (high - low) * u


ISHIGAMI_S1 = np.array([0.3139, 0.4424, 0.0])
ISHIGAMI_ST = np.array([0.5576, 0.4424, 0.2437])
G_A = np.array([0.0, 1.0, 4.5, 9.0, 99.0, 99.0])


def g_function(x, a=G_A):
    return np.prod((np.abs(4.0 * x - 2.0) + a) / (1.0 + a), axis=1)


def g_exact(a=G_A):
    vi = 1.0 / (3.0 * (1.0 + a) ** 2)
    v = np.prod(1.0 + vi) - 1.0
    st = np.array([vi[i] * np.prod(np.delete(1.0 + vi, i)) for i in range(a.size)]) / v
    return vi / v, st


def run(func, ppfs, n, sequence, seed=11):
    unit = saltelli_unit(len(ppfs), 0, n, seed=seed, sequence=sequence)
    a, b, ab = saltelli_design(unit, ppfs)
    fa, fb, fab = split_outputs(func(stack_design(a, b, ab)), n, len(ppfs))
    return sobol_indices(fa, fb, fab, n_boot=1000, seed=seed), (a, b, ab, fa, fb, fab)


def assert_inside_widened_ci(estimate, ci, exact, widen=2.0):
    """exact within the 95 % bootstrap interval widened by ``widen`` about its centre.

    A 95 % interval spans about +-1.96 standard errors; doubled it spans +-3.9 s.e., so a
    correct estimator misses with probability ~1e-4 per index, a biased one (bias > 4 s.e.)
    is caught."""
    centre = ci.mean(axis=1)
    half = widen * np.diff(ci, axis=1)[:, 0] / 2.0
    assert np.all(np.abs(exact - centre) <= half), (estimate, ci, exact)


@pytest.mark.parametrize("sequence", ["random", "sobol"])
def test_ishigami_indices_inside_bootstrap_ci(sequence):
    ppfs = [uniform_ppf(-PI, PI)] * 3
    res, _ = run(ishigami, ppfs, 2**14, sequence)
    assert_inside_widened_ci(res.s1, res.s1_ci, ISHIGAMI_S1)
    assert_inside_widened_ci(res.st, res.st_ci, ISHIGAMI_ST)
    # the intervals are informative: +-0.03 at N = 16384 (analytic s.e. of S1 ~ 0.01)
    assert res.max_halfwidth < 0.03
    assert np.all(res.s1_ci[:, 0] <= res.s1) and np.all(res.s1 <= res.s1_ci[:, 1])
    # and the point estimates are close in absolute terms
    np.testing.assert_allclose(res.s1, ISHIGAMI_S1, atol=0.03)
    np.testing.assert_allclose(res.st, ISHIGAMI_ST, atol=0.03)
    assert res.n == 2**14 and res.n_dropped == 0


def test_g_function_indices_inside_bootstrap_ci():
    s1, st = g_exact()
    # by hand: V1 = 1/3, V2 = 1/12, V = prod(1 + V_i) - 1 = 0.46533 -> S1 = 0.7163, 0.1791
    np.testing.assert_allclose(s1[:2], [0.7163, 0.1791], atol=1e-4)
    res, _ = run(g_function, [uniform_ppf(0.0, 1.0)] * G_A.size, 2**13, "sobol")
    assert_inside_widened_ci(res.s1, res.s1_ci, s1)
    assert_inside_widened_ci(res.st, res.st_ci, st)
    assert res.max_halfwidth < 0.04


def salib_layout(a, b, ab):
    """SALib's row order for calc_second_order=False: per base row A, AB_1..AB_d, B."""
    n, d = a.shape
    x = np.empty((n, d + 2, d))
    x[:, 0], x[:, -1] = a, b
    for i in range(d):
        x[:, 1 + i] = ab[i]
    return x.reshape(-1, d)


@pytest.mark.parametrize(
    "func,ppfs",
    [
        (ishigami, [uniform_ppf(-PI, PI)] * 3),
        (g_function, [uniform_ppf(0.0, 1.0)] * 6),
    ],
)
def test_same_estimates_as_salib(func, ppfs):
    from SALib.analyze import sobol as salib_sobol

    d = len(ppfs)
    res, (a, b, ab, *_) = run(func, ppfs, 1024, "sobol")
    y = func(salib_layout(a, b, ab))
    problem = {"num_vars": d, "names": [f"x{i}" for i in range(d)], "bounds": [[0, 1]] * d}
    ref = salib_sobol.analyze(problem, y, calc_second_order=False, num_resamples=10, seed=1)
    np.testing.assert_allclose(res.s1, ref["S1"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.st, ref["ST"], rtol=0, atol=1e-12)


def test_dropped_rows_and_constant_output():
    ppfs = [uniform_ppf(-PI, PI)] * 3
    _, (a, b, ab, fa, fb, fab) = run(ishigami, ppfs, 512, "random")
    fab = fab.copy()
    fab[5, 1] = np.nan
    res = sobol_indices(fa, fb, fab)
    ref = sobol_indices(np.delete(fa, 5), np.delete(fb, 5), np.delete(fab, 5, axis=0))
    assert res.n == 511 and res.n_dropped == 1
    np.testing.assert_array_equal(res.s1, ref.s1)
    with pytest.raises(ValueError, match="zero variance"):
        sobol_indices(np.ones(8), np.ones(8), np.ones((8, 2)))


def test_unit_sample_is_a_function_of_the_point_index():
    for sequence in ("sobol", "random"):
        whole = saltelli_unit(3, 0, 4096, seed=5, sequence=sequence)
        tail = saltelli_unit(3, 1024, 4096, seed=5, sequence=sequence)
        np.testing.assert_array_equal(whole[1024:], tail)
        assert whole.shape == (4096, 6) and 0.0 < whole.min() and whole.max() < 1.0
    assert not np.array_equal(saltelli_unit(3, 0, 8, seed=5), saltelli_unit(3, 0, 8, seed=6))


def test_design_columns():
    unit = saltelli_unit(2, 0, 16, seed=0)
    a, b, ab = saltelli_design(unit, [uniform_ppf(0.0, 1.0), uniform_ppf(10.0, 20.0)])
    np.testing.assert_array_equal(a[:, 0], unit[:, 0])
    np.testing.assert_allclose(b[:, 1], 10.0 + 10.0 * unit[:, 3])
    np.testing.assert_array_equal(ab[0][:, 0], b[:, 0])
    np.testing.assert_array_equal(ab[0][:, 1], a[:, 1])
    np.testing.assert_array_equal(ab[1][:, 1], b[:, 1])


def counting(func):
    """``func`` wrapped, and the list it appends the number of points of each call to."""
    seen = []

    def evaluate(x):
        seen.append(x.shape[0])
        return func(x)

    return evaluate, seen


def test_adaptive_growth_evaluates_each_point_once_and_stops_at_target():
    ppfs = [uniform_ppf(-PI, PI)] * 3
    evaluate, seen = counting(ishigami)
    steps = []
    grown = adaptive_sobol(
        evaluate,
        ppfs,
        n_start=256,
        target_halfwidth=0.05,
        max_n=2**15,
        seed=3,
        n_boot=300,
        on_step=steps.append,
    )
    res = grown.result
    n_steps = len(steps)
    assert res.max_halfwidth < 0.05 and grown.converged and grown.steps == tuple(steps)
    assert all(s.max_halfwidth >= 0.05 for s in steps[:-1])
    assert [s.n for s in steps] == [256 * 2**k for k in range(n_steps)]
    assert sum(seen) == res.n * 5  # N (d + 2) evaluations in all: none repeated
    # the grown design equals the one drawn at once
    whole, _ = run(ishigami, ppfs, res.n, "sobol", seed=3)
    np.testing.assert_allclose(res.s1, whole.s1, rtol=0, atol=1e-13)
    # max_n caps the growth
    capped = adaptive_sobol(
        ishigami, ppfs, n_start=256, target_halfwidth=1e-6, max_n=1024, seed=3, n_boot=100
    )
    assert capped.result.n == capped.n == 1024 and not capped.converged


# --- the study driver, with a closed-form stand-in for the engine's BatchEvaluator ----------

SMALL_STUDY = (
    """
[study]
model = "howitzer"
design = "sobol"
n_samples = 256
seed = 7
"""
    + K_T_NEAR
    + M_T
)
C1, C2, M0 = 1e-5, 0.1, 95.8


class FakeEvaluator:
    """f = C1 K_t + C2 (m_t - M0)^2 with its exact gradients; status 1 where ``fail(x)``."""

    def __init__(self, fail=None):
        self.fail = fail
        self.calls = 0

    def __call__(self, inputs):
        self.calls += 1
        k, m = inputs["K_t"], inputs["m_t"]
        status = np.zeros(k.size, dtype=np.int8)
        if self.fail is not None:
            status[self.fail(k, m)] = 1
        f = np.where(status == 0, C1 * k + C2 * (m - M0) ** 2, np.nan)
        return EvaluatedRows(
            {"mlrf_hz": f, "status": status, "mlrf_label": np.where(m > M0, "heavy", "light")},
            gradient=np.column_stack([np.full(k.size, C1), 2 * C2 * (m - M0)]),
            gradient_names=("K_t", "m_t"),
        )


@pytest.mark.slow
def test_study_driver_wires_design_gradients_and_constants():
    from jaxvib.study import parse_study_text

    study = parse_study_text(SMALL_STUDY, source="small.toml")
    res = study_sensitivity(study, n=2048, n_boot=400, evaluator=FakeEvaluator())
    s, g = res.sobol, res.dgsm
    assert s.names == ("K_t", "m_t") and s.n == 2048 and res.n_evaluations == 2048 * 4
    # the A matrix the driver used, rebuilt independently: DGSM must be its mean g^2
    unit = saltelli_unit(2, 0, 2048, seed=7, sequence="sobol")
    a, _, _ = saltelli_design(unit, [v.ppf for v in study.varied])
    nu_m = np.mean((2 * C2 * (a[:, 1] - M0)) ** 2)
    np.testing.assert_allclose(g.nu, [C1**2, nu_m], rtol=1e-12)
    var_k, var_m = (v.variance() for v in study.varied)
    np.testing.assert_allclose(
        g.bound, [C1**2 * (2e5) ** 2 / PI**2 / s.variance, nu_m * 25.0 / s.variance], rtol=1e-12
    )
    mean_gm = np.mean(2 * C2 * (a[:, 1] - M0))
    np.testing.assert_allclose(
        g.linear_share, [C1**2 * var_k / s.variance, mean_gm**2 * var_m / s.variance], rtol=1e-12
    )
    # additive f: S_i = ST_i = Var_i(f) / Var f, exact from the input distributions
    rng_m = study.varied[1].ppf(np.random.default_rng(0).random(2_000_000))
    v1, v2 = C1**2 * var_k, np.var(C2 * (rng_m - M0) ** 2)
    exact = np.array([v1, v2]) / (v1 + v2)
    assert_inside_widened_ci(s.s1, s.s1_ci, exact)
    assert_inside_widened_ci(s.st, s.st_ci, exact)
    assert set(res.labels) == {"heavy", "light"} and sum(res.labels.values()) == 2048
    meta = res.metadata()
    assert meta["study_hash"] == study.content_hash() and meta["seed"] == "7"
    assert [r["parameter"] for r in res.rows()] == ["K_t", "m_t"]


def test_study_driver_drops_failed_designs_and_grows():
    from jaxvib.study import parse_study_text

    study = parse_study_text(SMALL_STUDY, source="small.toml")
    fake = FakeEvaluator(fail=lambda k, m: m > 108.0)
    res = study_sensitivity(
        study, n=256, target_halfwidth=1e-9, max_n=1024, n_boot=100, evaluator=fake
    )
    assert fake.calls == 3  # N = 256, 512, 1024: each new block evaluated once
    assert not res.converged and res.sobol.n + res.sobol.n_dropped == 1024
    assert res.sobol.n_dropped > 0 and res.n_failed >= res.sobol.n_dropped
    # gradients of designs that are not ok never enter DGSM (GRADIENT_RULE), though finite here
    assert res.n_not_ok > 0 and res.dgsm.n == 1024 - res.n_not_ok


class ClusteredEvaluator(FakeEvaluator):
    """As FakeEvaluator, but a repeated selected eigenvalue (mlrf_cluster 2) where m_t > 100
    (its grad_* there is a deliberately wrong value) and < 1 % frame energy where K_t > 3e5."""

    def __call__(self, inputs):
        out = super().__call__(inputs)
        k, m = inputs["K_t"], inputs["m_t"]
        gradient = out.gradient.copy()
        gradient[m > 100.0, 1] = 1e9
        columns = {
            **out,
            "mlrf_cluster": np.where(m > 100.0, 2, 1).astype(np.int8),
            "mlrf_frame_share": np.where(k > 3e5, 0.001, 0.5),
        }
        return EvaluatedRows(columns, gradient, out.gradient_names)


def test_gradient_statistics_exclude_clustered_samples():
    from jaxvib.analysis.study_sensitivity import GRADIENT_RULE, GRADIENT_RULE_NAME
    from jaxvib.study import parse_study_text

    study = parse_study_text(SMALL_STUDY, source="small.toml")
    res = study_sensitivity(study, n=1024, n_boot=100, evaluator=ClusteredEvaluator())
    unit = saltelli_unit(2, 0, 1024, seed=7, sequence="sobol")
    a, b, ab = saltelli_design(unit, [v.ppf for v in study.varied])
    keep = a[:, 1] <= 100.0
    assert res.n_flagged == int(np.count_nonzero(~keep)) > 0 and res.n_not_ok == 0
    assert res.dgsm.n == int(np.count_nonzero(keep)) and res.dgsm.n_dropped == res.n_flagged
    nu_m = np.mean((2 * C2 * (a[keep, 1] - M0)) ** 2)  # the wrong 1e9 slopes never enter
    np.testing.assert_allclose(res.dgsm.nu, [C1**2, nu_m], rtol=1e-12)
    # the low-frame warning counts every ok evaluation (A, B and AB_i)
    x = np.concatenate([a, b, *ab])
    assert res.low_frame_fraction == pytest.approx(np.mean(x[:, 0] > 3e5), abs=1e-15)
    assert res.low_frame_warning is not None and res.rule_name in res.low_frame_warning
    meta = res.metadata()
    assert (
        meta["gradient_rule"] == GRADIENT_RULE and meta["gradient_rule_name"] == GRADIENT_RULE_NAME
    )
    assert meta["n_flagged_cluster"] == str(res.n_flagged) and meta["rule"] == res.rule_text


def test_unit_sample_is_the_studies_unit_sample():
    """One source of unit-cube points: the Saltelli base points are jaxvib.sampling's."""
    from jaxvib.sampling import unit_samples

    for sequence, design in (("sobol", "sobol"), ("random", "mc")):
        got = saltelli_unit(3, 16, 80, seed=9, sequence=sequence)
        np.testing.assert_array_equal(got, unit_samples(design, 6, 9, 16, 80, 80))
    with pytest.raises(ValueError, match="sequence"):
        saltelli_unit(3, 0, 8, seed=1, sequence="lhs")


# --- second order (Saltelli 2002) -------------------------------------------------------------


def run_second_order(func, ppfs, n, seed=11, n_boot=1000):
    d = len(ppfs)
    a, b, ab = saltelli_design(saltelli_unit(d, 0, n, seed=seed), ppfs)
    ba = ba_design(a, b)
    outs = split_outputs_second_order(func(stack_design(a, b, ab, ba)), n, d)
    return sobol_indices(*outs, n_boot=n_boot, seed=seed), (a, b, ab, ba)


# Ishigami: x3 acts only through its product with x1, so S13 = ST3 and the other pairs are 0
ISHIGAMI_S2 = {(0, 1): 0.0, (0, 2): ISHIGAMI_ST[2], (1, 2): 0.0}


def test_ishigami_second_order_inside_bootstrap_ci():
    res, _ = run_second_order(ishigami, [uniform_ppf(-PI, PI)] * 3, 2**13)
    pairs = list(ISHIGAMI_S2)
    est = np.array([res.s2[p] for p in pairs])
    ci = np.array([res.s2_ci[p] for p in pairs])
    assert_inside_widened_ci(est, ci, np.array(list(ISHIGAMI_S2.values())))
    assert np.all(np.isnan(res.s2[np.tril_indices(3)]))
    rows = res.s2_rows()
    assert [(r["parameter_i"], r["parameter_j"]) for r in rows] == [
        ("x1", "x2"),
        ("x1", "x3"),
        ("x2", "x3"),
    ]
    # adding BA_i changes only the centring of S1: still inside its CI
    assert_inside_widened_ci(res.s1, res.s1_ci, ISHIGAMI_S1)


def test_second_order_equals_salib_on_the_same_samples():
    from SALib.analyze import sobol as salib_sobol

    d, n, boot = 3, 1024, 2000
    res, (a, b, ab, ba) = run_second_order(ishigami, [uniform_ppf(-PI, PI)] * d, n, n_boot=boot)
    x = np.empty((n, 2 * d + 2, d))  # SALib's order: A, AB_1..AB_d, BA_1..BA_d, B
    x[:, 0], x[:, -1] = a, b
    for i in range(d):
        x[:, 1 + i], x[:, 1 + d + i] = ab[i], ba[i]
    problem = {"num_vars": d, "names": ["a", "b", "c"], "bounds": [[0, 1]] * d}
    ref = salib_sobol.analyze(
        problem, ishigami(x.reshape(-1, d)), calc_second_order=True, num_resamples=boot, seed=2
    )
    np.testing.assert_allclose(res.s1, ref["S1"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.st, ref["ST"], rtol=0, atol=1e-12)
    iu = np.triu_indices(d, k=1)
    np.testing.assert_allclose(res.s2[iu], ref["S2"][iu], rtol=0, atol=1e-12)
    # both intervals estimate the same bootstrap spread from 2000 replicates: the Monte-Carlo
    # error of SALib's normal half-width (1.96 sd) is 1/sqrt(2 B) = 1.6 %, of our 2.5 %
    # percentile about sqrt(.025 .975 / B) / phi(1.96) / 1.96 = 3 %; 4 combined s.e. = 14 %
    half = (res.s2_ci[..., 1] - res.s2_ci[..., 0])[iu] / 2.0
    np.testing.assert_allclose(half, ref["S2_conf"][iu], rtol=0.14)


def test_adaptive_second_order_grows_once_and_records_the_history():
    from jaxvib.report.convergence import convergence_rows

    ppfs = [uniform_ppf(-PI, PI)] * 3
    evaluate, seen = counting(ishigami)
    grown = adaptive_sobol(
        evaluate,
        ppfs,
        n_start=128,
        target_halfwidth=1e-6,
        max_n=512,
        seed=3,
        n_boot=100,
        second_order=True,
    )
    res = grown.result
    assert [s.n for s in grown.steps] == [128, 256, 512]
    assert sum(seen) == 512 * (2 * 3 + 2) and grown.fba.shape == (512, 3)
    whole, _ = run_second_order(ishigami, ppfs, 512, seed=3, n_boot=100)
    np.testing.assert_allclose(res.s2, whole.s2, rtol=0, atol=1e-13, equal_nan=True)
    rows = convergence_rows(grown.steps)
    assert len(rows) == 3 * (3 + 3 + 3)  # per N: S1 and ST of 3 inputs, S2 of 3 pairs
    s2_13 = [r for r in rows if r["index"] == "S2" and r["parameter"] == "x1:x3"]
    assert [r["n"] for r in s2_13] == [128, 256, 512]
    assert s2_13[-1]["value"] == pytest.approx(float(res.s2[0, 2]), abs=0)
