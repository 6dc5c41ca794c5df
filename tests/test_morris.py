"""Morris screening against closed forms, SALib's analyze on the same trajectories, and the
exact gradients."""

from __future__ import annotations

import numpy as np
import pytest
from studies import K_T_NEAR
from test_sobol import C1, C2, G_A, M0, SMALL_STUDY, FakeEvaluator, g_function

from jaxvib.analysis.morris import study_morris
from jaxvib.estimators.morris import (
    gradient_agreement,
    morris_indices,
    morris_trajectories,
    step,
    unit_to_quantile,
)


def test_trajectories_move_each_input_once_by_delta_on_the_grid():
    levels, d = 6, 5
    traj = morris_trajectories(d, 40, levels=levels, seed=2)
    assert traj.shape == (40, d + 1, d)
    grid = np.arange(levels) / (levels - 1)
    assert np.all(np.min(np.abs(traj[..., None] - grid), axis=-1) < 1e-12)
    diff = np.diff(traj, axis=1)
    moved = np.abs(diff) > 1e-12
    assert np.all(moved.sum(axis=2) == 1) and np.all(moved.sum(axis=1) == 1)
    np.testing.assert_allclose(np.abs(diff[moved]), step(levels), rtol=0, atol=1e-12)
    assert np.array_equal(unit_to_quantile(traj, levels), traj)  # the standard grid: q = u
    q = unit_to_quantile(traj, levels, "centred-quantile")
    assert q.min() == pytest.approx(1 / (2 * levels)) and q.max() == pytest.approx(1 - q.min())


def test_linear_function_effects_are_its_slopes():
    b = np.array([2.0, -1.0, 0.0, 0.5])
    traj = morris_trajectories(4, 30, seed=1)
    res = morris_indices(traj, traj @ b)
    np.testing.assert_allclose(res.mu, b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.mu_star, np.abs(b), rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.sigma, 0.0, rtol=0, atol=1e-12)


def test_quadratic_mean_effect_is_the_mean_derivative():
    """f = u1^2: each EE is 2 u_lo + Delta with u_lo uniform on {0, 1/3} (p = 4), so
    E[EE] = 2/6 + 2/3 = 1 = E[f'(U)] for U ~ U(0, 1)."""
    traj = morris_trajectories(2, 400, seed=3)
    res = morris_indices(traj, traj[..., 0] ** 2)
    se = res.sigma[0] / np.sqrt(res.n_trajectories)
    assert abs(res.mu[0] - 1.0) <= 4 * se and res.mu_star[1] == 0.0


def test_same_indices_as_salib_on_the_same_trajectories():
    from SALib.analyze import morris as salib_morris

    d, r, boot = 6, 300, 2000
    traj = morris_trajectories(d, r, seed=4)
    x = traj.reshape(-1, d)
    y = g_function(x, G_A)
    res = morris_indices(traj, y.reshape(r, d + 1), n_boot=boot)
    problem = {"num_vars": d, "names": [f"x{i}" for i in range(d)], "bounds": [[0, 1]] * d}
    ref = salib_morris.analyze(problem, x, y, num_resamples=boot, num_levels=4, seed=5)
    for key, ours in (("mu", res.mu), ("mu_star", res.mu_star), ("sigma", res.sigma)):
        np.testing.assert_allclose(ours, ref[key], rtol=0, atol=1e-12)
    # both estimate the bootstrap spread of mu* from 2000 replicates: 4 combined MC s.e. of
    # a normal half-width (1.6 %) and a percentile one (3 %) = 14 %
    half = np.diff(res.mu_star_ci, axis=1)[:, 0] / 2.0
    np.testing.assert_allclose(half, ref["mu_star_conf"], rtol=0.14)


UNIFORM_STUDY = (
    """
[study]
model = "howitzer"
seed = 11
"""
    + K_T_NEAR
    + """\
[vary.m_t]
distribution = "uniform"
low = 80.0
high = 110.0
"""
)


class RecordingEvaluator(FakeEvaluator):
    def __call__(self, inputs):
        self.inputs = {k: np.asarray(v) for k, v in inputs.items()}
        return super().__call__(inputs)


def test_standard_grid_is_salibs_design_and_analysis():
    """Default mapping: the levels at the bounds as SALib's ``morris.sample`` puts them, and
    SALib's ``analyze`` on the very points and outputs the study evaluated gives the same mu,
    mu*, sigma (SALib divides by the unit step Delta, as jaxvib does)."""
    from SALib.analyze import morris as salib_morris
    from SALib.sample import morris as salib_sample

    from jaxvib.study import parse_study_text

    study = parse_study_text(UNIFORM_STUDY, source="uniform.toml")
    bounds = [[1.5e5, 3.5e5], [80.0, 110.0]]
    problem = {"num_vars": 2, "names": ["K_t", "m_t"], "bounds": bounds}
    ev = RecordingEvaluator()
    r = 60
    res = study_morris(study, r=r, n_boot=100, evaluator=ev)
    x = np.column_stack([ev.inputs["K_t"], ev.inputs["m_t"]])
    ref_x = salib_sample.sample(problem, 50, num_levels=4, seed=3)
    for j, (lo, hi) in enumerate(bounds):
        grid = lo + np.arange(4) / 3 * (hi - lo)
        assert np.allclose(np.unique(x[:, j]), grid, rtol=1e-12)
        assert set(np.round(np.unique(ref_x[:, j]), 6)) <= set(np.round(grid, 6))
    y = C1 * x[:, 0] + C2 * (x[:, 1] - M0) ** 2
    ref = salib_morris.analyze(problem, x, y, num_levels=4, num_resamples=100, seed=1)
    m = res.morris
    scale = np.max(np.abs(ref["mu_star"]))  # round-off of a differenced output: eps-sized
    for key, ours in (("mu", m.mu), ("mu_star", m.mu_star), ("sigma", m.sigma)):
        np.testing.assert_allclose(ours, ref[key], rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(res.step_x[:, 0], [2e5 * 2 / 3, 30.0 * 2 / 3], rtol=1e-12)
    # the centred mapping is another design: its K_t effects are (p - 1) / p of the grid's
    centred = study_morris(study, r=r, n_boot=100, mapping="centred-quantile",
                           evaluator=FakeEvaluator())  # fmt: skip
    assert centred.morris.mu_star[0] == pytest.approx(0.75 * m.mu_star[0], rel=1e-12)


def test_standard_grid_refuses_an_unbounded_input():
    from jaxvib.study import parse_study_text

    text = UNIFORM_STUDY.replace(
        'distribution = "uniform"\nlow = 80.0\nhigh = 110.0',
        'distribution = "lognormal"\nsigma = 0.05',
    )
    study = parse_study_text(text, source="open.toml")
    with pytest.raises(ValueError, match=r"open.toml: .*m_t \(lognormal\) is unbounded"):
        study_morris(study, r=10, evaluator=FakeEvaluator())
    res = study_morris(study, r=10, n_boot=20, mapping="centred-quantile",
                       evaluator=FakeEvaluator())  # fmt: skip
    assert np.all(np.isfinite(res.morris.mu_star))
    with pytest.raises(ValueError, match="mapping must be one of"):
        study_morris(study, r=10, mapping="centered", evaluator=FakeEvaluator())


def test_failed_trajectories_are_dropped():
    traj = morris_trajectories(3, 20, seed=6)
    y = traj.sum(axis=2)
    y[4, 2] = np.nan
    res = morris_indices(traj, y)
    assert res.n_trajectories == 19 and res.n_dropped == 1 and res.effects.shape == (19, 3)
    with pytest.raises(ValueError, match="levels must be even"):
        morris_trajectories(3, 10, levels=5)
    with pytest.raises(ValueError, match="r must be an integer >= 2"):
        morris_trajectories(3, 1)


def test_linear_gradients_agree_exactly():
    b = np.array([3.0, -1.0, 0.2])
    traj = morris_trajectories(3, 50, seed=7)
    res = morris_indices(traj, traj @ b)
    agree = gradient_agreement(res, np.tile(b, (50 * 4, 1)))
    np.testing.assert_allclose(agree.ratio, 1.0, rtol=1e-12)
    assert agree.spearman_mu_star_dgsm == pytest.approx(1.0) and agree.same_top


def test_study_driver_maps_quantiles_and_compares_gradients():
    from jaxvib.study import parse_study_text

    study = parse_study_text(SMALL_STUDY, source="small.toml")
    c1, width = 1e-5, 2e5
    # K_t is uniform and f linear in it: EE = C1 (high - low) dq/du = its gradient in u, with
    # dq/du = 1 on the standard grid and (p - 1) / p centred
    for mapping, slope in (("grid", 1.0), ("centred-quantile", 3 / 4)):
        res = study_morris(study, r=200, n_boot=100, mapping=mapping, evaluator=FakeEvaluator())
        m, a = res.morris, res.agreement
        assert m.mu[0] == pytest.approx(c1 * width * slope, rel=1e-12)
        assert a.gradient_mu_star[0] == pytest.approx(m.mu_star[0], rel=1e-12)
        np.testing.assert_allclose(res.step_x[0], width * slope * 2 / 3, rtol=1e-12)
        assert res.mapping == mapping and res.metadata()["mapping"] == mapping
    assert res.n_evaluations == 200 * 3 and res.n_failed == 0 and a.n_points == 600
    frame = res.to_frame()
    assert list(frame.columns[:2]) == ["parameter", "distribution"] and "ratio" in frame
    failing = study_morris(
        study, r=50, n_boot=50, evaluator=FakeEvaluator(fail=lambda k, mt: mt > 100.0)
    )
    assert failing.morris.n_dropped > 0 and failing.n_failed > 0
    corr = parse_study_text(SMALL_STUDY + '[correlation]\n"K_t,m_t" = 0.5\n', source="c.toml")
    with pytest.raises(ValueError, match="independent inputs"):
        study_morris(corr, r=10, evaluator=FakeEvaluator())


def test_report_lines_json_and_figure(tmp_path):
    from jaxvib.report.morris import morris_json, morris_lines, morris_png
    from jaxvib.study import parse_study_text

    study = parse_study_text(SMALL_STUDY, source="small.toml")
    res = study_morris(study, r=40, n_boot=50, evaluator=FakeEvaluator())
    text = "\n".join(morris_lines(res))
    assert "Morris screening: 40 trajectories (0 dropped), 4 levels" in text
    assert "mapping grid: quantile q = u, levels at each input's bounds" in text
    assert "Spearman rank correlation of mu* with sqrt(nu_u)" in text
    obj = morris_json(res, {})
    assert set(obj["parameters"]) == {"K_t", "m_t"} and obj["n_trajectories"] == "40"
    assert morris_png(res, tmp_path / "m.png").read_bytes()[:4] == b"\x89PNG"
