"""SALib interop both ways: a SALib problem -> a jaxvib Study, jaxvib's Sobol result -> SALib's
ResultDict; each checked against SALib itself."""

from __future__ import annotations

import numpy as np
import pytest
from SALib.analyze import sobol as salib_sobol
from SALib.sample import sobol as salib_sample
from SALib.test_functions import Ishigami
from SALib.util import ResultDict, _nonuniform_scale_samples

from jaxvib.analysis.salib_export import to_salib
from jaxvib.estimators.sobol import sobol_indices
from jaxvib.study import StudyError, default_study
from jaxvib.study.salib import from_salib

U = np.linspace(0.01, 0.99, 25)
EPS = np.finfo(np.float64).eps


def test_the_default_studys_inputs_round_trip():
    """Names and uniform bounds of the default study give back its inputs, targets included
    (tied springs, blocks moved with their mounts)."""
    base = default_study()
    problem = {
        "num_vars": len(base.varied),
        "names": list(base.varied_names),
        "bounds": [list(v.support()) for v in base.varied],
    }
    study = from_salib(problem, n_samples=256, seed=3)
    assert study.varied_names == base.varied_names
    assert study.inputs == base.inputs
    assert study.n_samples == 256 and study.seed == 3 and study.model == base.model
    for mine, theirs in zip(study.varied, base.varied, strict=True):
        assert mine.distribution == "uniform"
        np.testing.assert_array_equal(mine.ppf(U), theirs.ppf(U))


@pytest.mark.parametrize(
    "dist, bounds",
    [
        ("unif", [500.0, 1500.0]),
        ("lognorm", [np.log(900.0), 0.2]),
        ("triang", [500.0, 1500.0, 0.3]),
        ("truncnorm", [500.0, 1500.0, 900.0, 200.0]),
    ],
)
def test_each_distribution_maps_as_salib_scales_it(dist, bounds):
    """The study's ppf equals SALib's own scaling of the same unit points, to round-off
    (a few ulps of the value: both evaluate the same scipy ppf, SALib by a different path)."""
    problem = {"num_vars": 1, "names": ["m_dv"], "bounds": [bounds], "dists": [dist]}
    study = from_salib(problem)
    theirs = _nonuniform_scale_samples(U[:, None].copy(), [bounds], [dist])[:, 0]
    np.testing.assert_allclose(study.varied[0].ppf(U), theirs, rtol=64 * EPS)


def test_bad_problems_name_the_key_and_value():
    with pytest.raises(StudyError, match="'nope' is neither a parameter"):
        from_salib({"names": ["nope"], "bounds": [[1.0, 2.0]]})
    with pytest.raises(StudyError, match="'bounds' has 1 entries for 2 names"):
        from_salib({"names": ["K_t", "m_dv"], "bounds": [[1.0, 2.0]]})
    with pytest.raises(StudyError, match="'weibull' has no jaxvib counterpart"):
        from_salib({"names": ["m_dv"], "bounds": [[1.0, 2.0]], "dists": ["weibull"]})
    with pytest.raises(StudyError, match="groups"):
        from_salib({"names": ["m_dv"], "bounds": [[1.0, 2.0]], "groups": ["g"]})
    with pytest.raises(StudyError, match="m_dv"):  # a mass must stay > 0: normal refused
        from_salib({"names": ["m_dv"], "bounds": [[900.0, 100.0]], "dists": ["norm"]})
    # SALib's lognorm entry is [ln-mean, ln-sd]: a median in its place overflowed exp
    with pytest.raises(StudyError, match=r"input 'K_t': .*\[ln-mean, ln-sd\].* logarithm 12\.388"):
        from_salib({"names": ["K_t"], "bounds": [[2.4e5, 0.1]], "dists": ["lognorm"]})
    with pytest.raises(StudyError, match="K_t is a stiffness"):  # finite but absurd: the check
        from_salib({"names": ["K_t"], "bounds": [[700.0, 0.1]], "dists": ["lognorm"]})


def test_jaxvib_indices_as_salib_result_match_salib_analyze():
    """Same Ishigami outputs on SALib's own Saltelli sample through both estimators: SALib's
    S1 (Saltelli 2010) and ST (Jansen) are jaxvib's, so the point estimates agree to the
    round-off of N-term means of O(1) values (N eps, times a safety factor of 100)."""
    problem = {"num_vars": 3, "names": ["x1", "x2", "x3"], "bounds": [[-np.pi, np.pi]] * 3}
    n, d = 1024, 3
    x = salib_sample.sample(problem, n, calc_second_order=False, seed=5)
    y = Ishigami.evaluate(x)
    y = (y - y.mean()) / y.std()  # SALib normalises Y first; give jaxvib the same outputs
    theirs = salib_sobol.analyze(problem, y, calc_second_order=False, seed=5)
    step = d + 2
    fa, fb = y[0::step], y[d + 1 :: step]
    fab = np.column_stack([y[1 + j :: step] for j in range(d)])
    mine = to_salib(sobol_indices(fa, fb, fab, names=problem["names"], n_boot=200), problem)
    assert isinstance(mine, ResultDict)
    tol = 100 * n * EPS
    np.testing.assert_allclose(mine["S1"], theirs["S1"], atol=tol)
    np.testing.assert_allclose(mine["ST"], theirs["ST"], atol=tol)
    assert np.all(mine["S1_conf"] > 0) and np.all(mine["ST_conf"] > 0)
    total, first = mine.to_df()
    assert list(first.index) == problem["names"] and list(total.columns) == ["ST", "ST_conf"]
    with pytest.raises(ValueError, match="not the result's"):
        to_salib(sobol_indices(fa, fb, fab, names=["a", "b", "c"], n_boot=10), problem)


def test_results_have_to_frame():
    """A result's frame has one row per input with the result's own numbers."""
    rng = np.random.default_rng(0)
    fa, fb, fab = rng.normal(size=64), rng.normal(size=64), rng.normal(size=(64, 2))
    res = sobol_indices(fa, fb, fab, names=["a", "b"], n_boot=20)
    frame = res.to_frame()
    assert list(frame.index) == ["a", "b"]
    np.testing.assert_array_equal(frame["S1"], res.s1)
    np.testing.assert_array_equal(frame["ST_hi"], res.st_ci[:, 1])
    from jaxvib.estimators.dgsm import dgsm

    g = dgsm(
        rng.normal(size=(64, 2)), input_variances=[1.0, 2.0], poincare=[1.0, 1.0],
        output_variance=1.0, names=["a", "b"],
    )  # fmt: skip
    np.testing.assert_array_equal(g.to_frame()["nu"], g.nu)
