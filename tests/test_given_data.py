"""Given-data indices (partition S1, Borgonovo's delta, HSIC) against closed forms and SALib."""

from __future__ import annotations

import numpy as np
import pytest
from studies import K_T_WIDE, M_DV
from test_sobol import G_A, ISHIGAMI_S1, assert_inside_widened_ci, g_exact, g_function, ishigami

from jaxvib.estimators.given_data import (
    GRID_POINTS,
    borgonovo_delta,
    class_count,
    delta_partition,
    first_order_partition,
    given_data_indices,
    hsic,
    partition_first_order,
)

PI = np.pi


def ishigami_data(n, seed=0):
    x = np.random.default_rng(seed).uniform(-PI, PI, (n, 3))
    return x, ishigami(x)


def test_partition_estimators_are_salibs_on_the_same_data():
    from SALib.analyze import delta as salib_delta

    x, y = ishigami_data(3000)
    m = class_count(y.size)
    grid = np.linspace(y.min(), y.max(), GRID_POINTS)
    edges = np.linspace(0, y.size, m + 1)
    for i in range(3):
        assert delta_partition(x[:, i], y, m, grid) == pytest.approx(
            salib_delta.calc_delta(y, grid, x[:, i], edges), abs=1e-12
        )
        assert first_order_partition(x[:, i], y, m) == pytest.approx(
            salib_delta.sobol_first(y, x[:, i], edges), abs=1e-12
        )


def test_first_order_against_ishigami_and_sobol_g():
    x, y = ishigami_data(2**13, seed=1)
    s1, ci = partition_first_order(x, y, n_boot=100, seed=1)
    assert_inside_widened_ci(s1, ci, ISHIGAMI_S1)
    a = G_A[:4]
    xg = np.random.default_rng(2).random((2**13, 4))
    s1g, cig = partition_first_order(xg, g_function(xg, a), n_boot=100, seed=2)
    assert_inside_widened_ci(s1g, cig, g_exact(a)[0])


@pytest.mark.slow  # SALib's delta takes about 30 s here (three bootstrap modes, scipy KDEs)
def test_delta_against_salib_delta_on_the_same_data():
    import warnings

    from SALib.analyze import delta as salib_delta

    x, y = ishigami_data(1024, seed=3)
    ours, ci = borgonovo_delta(x, y, n_boot=20, seed=3)
    problem = {"num_vars": 3, "names": ["a", "b", "c"], "bounds": [[-PI, PI]] * 3}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = salib_delta.analyze(problem, x, y, num_resamples=20, seed=4, method="delta")
    # SALib's conf is 1.96 bootstrap sd; ours a 95 % interval: 4 combined standard errors
    se = np.hypot(np.diff(ci, axis=1)[:, 0] / 2, ref["delta_raw_conf"]) / 1.96
    assert np.all(np.abs(ours - ref["delta_raw"]) <= 4 * se), (ours, ref["delta_raw"], se)


def gaussian_hsic(rho, s_x, s_y, bx, by):
    """HSIC of (X, Y) bivariate normal (sds s_x, s_y, correlation rho) with Gaussian kernels
    of bandwidths bx, by: E[k l] - 2 E[k(X, X') l(Y, Y'')] + E[k] E[l], each term an expected
    exp(-v^T D v / 2) of a Gaussian difference vector v ~ N(0, C): det(I + C D)^-1/2."""
    dmat = np.diag([1 / bx**2, 1 / by**2])
    cxy = rho * s_x * s_y

    def term(c):
        return np.linalg.det(np.eye(2) + np.asarray(c) @ dmat) ** -0.5

    joint = term([[2 * s_x**2, 2 * cxy], [2 * cxy, 2 * s_y**2]])
    half = term([[2 * s_x**2, cxy], [cxy, 2 * s_y**2]])
    indep = term([[2 * s_x**2, 0], [0, 2 * s_y**2]])
    return joint - 2 * half + indep


def test_hsic_u_statistic_is_unbiased_for_the_gaussian_closed_form():
    rho, reps, n = 0.5, 40, 200
    cov = [[1.0, rho * 2.0], [rho * 2.0, 4.0]]
    rng = np.random.default_rng(6)
    values = []
    for _ in range(reps):
        xy = rng.multivariate_normal([0, 0], cov, n)
        values.append(hsic(xy[:, 0], xy[:, 1], bandwidths=(1.0, 2.0))[0])
    exact = gaussian_hsic(rho, 1.0, 2.0, 1.0, 2.0)
    se = np.std(values, ddof=1) / np.sqrt(reps)
    assert abs(np.mean(values) - exact) <= 4 * se, (np.mean(values), exact, se)
    assert gaussian_hsic(0.0, 1.0, 2.0, 1.0, 2.0) == pytest.approx(0.0, abs=1e-15)


def test_hsic_permutation_test_and_r2():
    rng = np.random.default_rng(7)
    x = rng.standard_normal(300)
    _, r2_dep, p_dep = hsic(x, x**2, n_permutations=50)
    _, r2_ind, p_ind = hsic(x, rng.standard_normal(300), n_permutations=50)
    # x^2 is uncorrelated with x but dependent on it: HSIC sees it
    assert p_dep == pytest.approx(1 / 51) and r2_dep > 10 * abs(r2_ind)
    assert p_ind > 0.01
    _, r2_same, _ = hsic(x, x)
    assert r2_same == pytest.approx(1.0, abs=1e-12)


def test_given_data_indices_frame_and_refusals():
    x, y = ishigami_data(600, seed=8)
    res = given_data_indices(x, y, n_boot=10, hsic_rows=200, hsic_permutations=10)
    frame = res.to_frame()
    assert list(frame["parameter"]) == ["x1", "x2", "x3"] and res.n_hsic_rows == 200
    assert res.n_classes == class_count(600) and frame["delta"].to_numpy() == pytest.approx(
        res.delta
    )
    with pytest.raises(ValueError, match="finite"):
        given_data_indices(np.where(x > 3, np.nan, x), y)
    with pytest.raises(ValueError, match="constant"):
        given_data_indices(x, np.ones(600))
    with pytest.raises(ValueError, match="n_boot"):
        given_data_indices(x, y, n_boot=1)


GD_STUDY = (
    """
[study]
design = "mc"
n_samples = 800
seed = 3
"""
    + K_T_WIDE
    + M_DV
    + """\
[vary.m_rp]
distribution = "uniform"
low = 100.0
high = 300.0
"""
)


def test_run_frame_keeps_and_drops_mixed_rows(tmp_path):
    import pandas as pd

    from jaxvib.analysis.given_data import given_data_frame
    from jaxvib.report.given_data import (
        given_data_json,
        given_data_lines,
        given_data_png,
        write_given_data,
    )
    from jaxvib.study import parse_study_text

    study = parse_study_text(GD_STUDY, source="gd.toml")
    rng = np.random.default_rng(9)
    u = rng.uniform(-PI, PI, (800, 3))
    frame = pd.DataFrame(
        {vp.name: vp.ppf((u[:, j] + PI) / (2 * PI)) for j, vp in enumerate(study.varied)}
    )
    frame["mlrf_hz"] = ishigami(u)
    frame["status"] = "ok"
    frame.loc[:49, "status"] = "mixed"
    frame.loc[50:59, "status"] = "no_mode"
    frame.loc[50:59, "mlrf_hz"] = np.nan
    kw = dict(n_boot=10, hsic_rows=200, hsic_permutations=10, hsic_subsets=2)
    res = given_data_frame(frame, study, directory="runs/x", **kw)
    assert res.kept.n == 790 and res.dropped.n == 740 and res.n_mixed == 50
    assert res.excluded == {"not usable": 10, "non-finite": 0}
    ref = given_data_indices(
        frame.loc[60:, list(study.varied_names)].to_numpy(),
        frame.loc[60:, "mlrf_hz"].to_numpy(),
        names=study.varied_names,
        seed=3,
        **kw,
    )
    np.testing.assert_allclose(res.dropped.s1, ref.s1, rtol=0, atol=1e-15)
    obj = given_data_json(res)
    assert obj["rows_ok_only"]["n"] == 740 and set(obj["rows_ok_and_mixed"]["parameters"]) == {
        "K_t",
        "m_dv",
        "m_rp",
    }
    text = "\n".join(given_data_lines(res))
    assert "rows ok and mixed (50 mixed, the default)" in text and "rows ok only" in text
    frame2 = res.to_frame()
    assert sorted(set(frame2["rows"])) == ["ok", "ok+mixed"] and len(frame2) == 6
    assert write_given_data(res, tmp_path / "g.csv").read_text().startswith('"parameter"')
    assert given_data_png(res, tmp_path / "g.png").read_bytes()[:4] == b"\x89PNG"
    clean = given_data_frame(frame.assign(status="ok", mlrf_hz=ishigami(u)), study, **kw)
    assert clean.dropped is None and "no mixed rows" in "\n".join(given_data_lines(clean))
    with pytest.raises(ValueError, match="runs/x: no column"):
        given_data_frame(frame.drop(columns=["m_rp"]), study, directory="runs/x")


def test_hsic_verdict_rests_on_every_subset_not_one():
    from jaxvib.estimators.given_data import HSIC_LEVEL, hsic_row_subsets

    subs = hsic_row_subsets(1000, 200, 5, seed=1)
    rows = np.concatenate(subs)
    assert len(subs) == 5 and np.unique(rows).size == 1000  # disjoint blocks, all rows
    few = hsic_row_subsets(600, 200, 5, seed=1)
    assert len(few) == 5 and all(np.unique(s).size == 200 for s in few)  # each its own draw
    assert [s.size for s in hsic_row_subsets(150, 200, 5, seed=1)] == [150]
    # x1 acts strongly, x2 weakly (its test rejects in some subsets of 60 rows, not all),
    # x3 not at all
    rng = np.random.default_rng(4)
    x = rng.uniform(-1, 1, (600, 3))
    y = np.sin(3 * x[:, 0]) + 0.5 * x[:, 1] + 0.3 * rng.standard_normal(600)
    res = given_data_indices(x, y, n_boot=5, hsic_rows=60, hsic_permutations=99, seed=2)
    # the verdict counts the subsets' own permutation tests (recomputed here, same seeds)
    subs = hsic_row_subsets(600, 60, 5, seed=3)
    for i in range(3):
        p = [hsic(x[s, i], y[s], n_permutations=99, seed=2 + i + 1000 * b)[2]
             for b, s in enumerate(subs)]  # fmt: skip
        r2 = [hsic(x[s, i], y[s])[1] for s in subs]
        assert res.hsic_rejected[i] == sum(v <= HSIC_LEVEL for v in p)
        assert res.hsic_pvalue[i] == np.median(p) and res.r2_hsic[i] == pytest.approx(np.mean(r2))
        assert res.r2_hsic_ci[i, 0] <= res.r2_hsic[i] <= res.r2_hsic_ci[i, 1]
    verdicts = res.hsic_verdicts()
    assert verdicts[0] == "dependent" and verdicts[2] == "not shown", verdicts
    assert verdicts[1].startswith("unstable"), verdicts
    frame = res.to_frame()
    assert list(frame["hsic_verdict"]) == verdicts and "r2_hsic_lo" in frame
