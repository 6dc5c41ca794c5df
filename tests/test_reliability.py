"""FORM (iHL-RF), importance sampling and the Nataf map against closed-form probabilities."""

from __future__ import annotations

import math

import numpy as np
import pytest
from closed_forms import parabola_exact
from records import assert_recorded
from scipy import special, stats
from studies import K_T_WIDE, wheel_hop_head

from jaxvib.analysis.reliability import ReliabilityProblem, mc_estimate, reliability
from jaxvib.analysis.reliability.transform import NatafTransform
from jaxvib.estimators.reliability.form import form_ihlrf, importance_sampling, inverse_form
from jaxvib.evaluate import EvaluatedRows
from jaxvib.study import VariedParameter

EPS = np.finfo(float).eps


def _vp(name, distribution, **args):
    return VariedParameter(name=name, targets={name: 0.0}, distribution=distribution, args=args)


def _counted(fn):
    """A limit state on u (n, d) from fn(u) -> (g, grad), every point ok."""

    def g(u):
        val, grad = fn(np.atleast_2d(u))
        return val, grad, np.ones(len(val), dtype=bool)

    return g


def test_linear_limit_state_in_normal_space_is_exact():
    a = np.array([1.0, -2.0, 0.5])
    beta0 = 3.2
    g = _counted(
        lambda u: (beta0 - u @ a / np.linalg.norm(a), np.tile(-a / np.linalg.norm(a), (len(u), 1)))
    )
    res = form_ihlrf(g, 3)
    assert res.converged
    # rounding bound: a few eps times beta (one HL-RF step lands on the plane exactly)
    assert abs(res.beta - beta0) <= 16 * EPS * beta0
    np.testing.assert_allclose(res.alpha, a / np.linalg.norm(a), rtol=0, atol=16 * EPS)
    np.testing.assert_allclose(res.importance.sum(), 1.0, rtol=0, atol=16 * EPS)
    assert res.p == pytest.approx(special.ndtr(-beta0), rel=64 * EPS * beta0**2)
    assert res.iterations == 1 and res.solver_calls == 2  # origin + one accepted step


def test_linear_limit_state_of_normal_inputs_through_the_transform():
    """g = c - sum a_i x_i with normal x: beta = (c - a.mu) / |a sigma| exactly."""
    mu, sd, a, c = np.array([10.0, 4.0]), np.array([2.0, 0.5]), np.array([1.0, 3.0]), 40.0
    t = NatafTransform.from_inputs(
        [_vp("p", "normal", mean=mu[0], sd=sd[0]), _vp("q", "normal", mean=mu[1], sd=sd[1])]
    )

    def fn(u):
        x = t.x_of_u(u)
        return c - x @ a, t.grad_u(u, np.tile(-a, (len(u), 1)))

    res = form_ihlrf(_counted(fn), 2)
    beta = (c - a @ mu) / np.linalg.norm(a * sd)
    assert res.converged and abs(res.beta - beta) <= 64 * EPS * beta
    np.testing.assert_allclose(res.importance, (a * sd) ** 2 / np.sum((a * sd) ** 2), atol=1e-12)


def test_lognormal_product_and_importance_sampling():
    """g = c - x1 x2, x_i lognormal: ln(x1 x2) is normal, so P(g <= 0) is closed form and the
    limit-state surface is a hyperplane in u (FORM exact), although g is non-linear in u."""
    m1, s1, m2, s2, c = 2.0, 0.3, 5.0, 0.2, 25.0
    t = NatafTransform.from_inputs(
        [_vp("a", "lognormal", median=m1, sigma=s1), _vp("b", "lognormal", median=m2, sigma=s2)]
    )

    def fn(u):
        x = t.x_of_u(u)
        grad_x = -np.column_stack([x[:, 1], x[:, 0]])
        return c - x[:, 0] * x[:, 1], t.grad_u(u, grad_x)

    beta = (math.log(c) - math.log(m1 * m2)) / math.hypot(s1, s2)
    res = form_ihlrf(_counted(fn), 2)
    # distance to the (flat) surface from the last iterate: |g| / |grad g| (Newton step)
    gnorm = np.linalg.norm(fn(res.u_star[None, :])[1])
    assert res.converged and abs(res.beta - beta) <= abs(res.g_star) / gnorm + 64 * EPS * beta
    exact = special.ndtr(-beta)
    imp = importance_sampling(_counted(fn), res.u_star, 4000, seed=3)
    # on a flat limit state the IS weights of hits have a small spread; exact lies in 4.5 se
    assert abs(imp.p - exact) <= 4.5 * imp.se
    assert imp.cov < 0.05


def test_curved_limit_state_form_error_is_measured_by_importance_sampling():
    """g = b0 - u1 + k u2^2: FORM gives Phi(-b0) (too high), the exact P is a 1-D integral."""
    b0, k = 3.0, 0.25

    def fn(u):
        return b0 - u[:, 0] + k * u[:, 1] ** 2, np.column_stack([-np.ones(len(u)), 2 * k * u[:, 1]])

    exact = parabola_exact(b0, k)
    res = form_ihlrf(_counted(fn), 2)
    assert res.converged and res.beta == pytest.approx(b0, rel=1e-10)
    imp = importance_sampling(_counted(fn), res.u_star, 20000, seed=5)
    assert abs(imp.p - exact) <= 4.5 * imp.se
    assert res.p - exact > 10 * imp.se  # FORM's error is larger than IS's noise, and seen


def test_ihlrf_step_control_on_a_strongly_nonlinear_limit_state():
    """g = 6 - u1 - 0.02 exp(2 u2)...: plain HL-RF overshoots; iHL-RF converges to the
    design point, checked against scipy SLSQP minimising |u| on g = 0."""
    from scipy.optimize import minimize

    def gval(u):
        return 4.0 - u[..., 0] + 0.5 * np.sin(2.0 * u[..., 1]) + 0.1 * u[..., 1] ** 2

    def fn(u):
        grad = np.column_stack([-np.ones(len(u)), np.cos(2 * u[:, 1]) + 0.2 * u[:, 1]])
        return gval(u), grad

    res = form_ihlrf(_counted(fn), 2)
    ref = minimize(
        lambda u: u @ u,
        np.array([4.0, 0.0]),
        jac=lambda u: 2 * u,
        method="SLSQP",
        constraints=[{"type": "eq", "fun": gval}],
        options={"ftol": 1e-14},
    )
    assert res.converged
    assert abs(gval(res.u_star)) <= 1e-8 * 4.0
    assert res.beta == pytest.approx(np.linalg.norm(ref.x), rel=1e-6)


def test_inverse_form_gives_the_target_beta():
    """h = sum u_i (a linear response): the lowest h on |u| = beta is -beta sqrt(d)."""

    def h(u):
        return u.sum(axis=1), np.ones_like(u), np.ones(len(u), dtype=bool)

    u, val, calls = inverse_form(h, 3, 2.5)
    assert val == pytest.approx(-2.5 * math.sqrt(3), rel=1e-9) and calls >= 1


def test_nataf_correlated_map_and_inverse():
    r = np.array([[1.0, 0.6], [0.6, 1.0]])
    vps = [_vp("a", "uniform", low=1.0, high=3.0), _vp("b", "lognormal", median=2.0, sigma=0.4)]
    t = NatafTransform.from_inputs(vps, r)
    u = np.random.default_rng(0).standard_normal((2000, 2))
    x = t.x_of_u(u)
    np.testing.assert_allclose(t.u_of_x(x), u, atol=1e-9)
    # Jacobian against central differences (error ~ h^2 f''' + eps x / h)
    h = 1e-5
    gx = np.random.default_rng(1).standard_normal((5, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = ((t.x_of_u(u[:5] + e) - t.x_of_u(u[:5] - e)) * gx).sum(axis=1) / (2 * h)
        np.testing.assert_allclose(t.grad_u(u[:5], gx)[:, j], fd, rtol=1e-6, atol=1e-8)
    # rank correlation of the copula: Spearman = 6/pi asin(r/2)
    rho = stats.spearmanr(x[:, 0], x[:, 1])[0]
    assert abs(rho - 6 / math.pi * math.asin(0.3)) < 4.0 / math.sqrt(len(u))


def test_unreachable_failure_set_is_reported_not_converged():
    def fn(u):  # g > 0.5 everywhere: no failure set
        return 0.5 + np.exp(-u[:, 0]), np.column_stack([-np.exp(-u[:, 0]), 0 * u[:, 0]])

    res = form_ihlrf(_counted(fn), 2, max_iter=200)
    assert not res.converged and "not reached" in res.message


def test_mc_estimate_below_and_above():
    v = np.arange(100.0)
    below = mc_estimate(v, 110, 110, 10.0, "below")
    above = mc_estimate(v, 110, 110, 89.5, "above")
    assert (below.count, below.n_ok, below.n_failed) == (10, 100, 10)
    assert above.count == 10 and above.ci[0] < 0.1 < above.ci[1]


def test_bad_direction_is_refused_before_any_solve():
    from jaxvib.study import default_study

    with pytest.raises(ValueError, match="direction"):
        reliability(default_study(), thresholds=[8.0], direction="sideways")


# the two inputs of both howitzer studies here (TwoRegionStub reads their distributions)
INPUTS = (
    K_T_WIDE
    + """\
[vary.m_dv]
distribution = "lognormal"
sigma = 0.1
"""
)
HOWITZER_STUDY = wheel_hop_head("mc", n_samples=1000, seed=5, chunk_size=1024) + INPUTS


@pytest.mark.slow
def test_howitzer_is_agrees_with_large_mc():
    from jaxvib.study import parse_study_text

    study = parse_study_text(HOWITZER_STUDY, source="test")
    prob = ReliabilityProblem(study)
    values, n, calls = prob.monte_carlo_values(40000, 11)
    f = float(np.quantile(values, 0.01))
    mc = mc_estimate(values, n, calls, f, "below")
    form, _ = prob.form(f, "below")
    assert form.converged
    imp = prob.importance(f, "below", form.u_star, 2000, 12)
    se_mc = (mc.ci[1] - mc.ci[0]) / (2 * 1.96)
    assert abs(imp.p - mc.p) <= 4.0 * math.hypot(imp.se, se_mc)
    assert imp.se < se_mc  # 2000 IS calls beat 40000 MC calls
    assert form.solver_calls < 100


def _app():
    import typer

    from jaxvib.cli.reliability import register

    app = typer.Typer()
    register(app)

    @app.callback()
    def _root():  # a group, so the command keeps its name
        pass

    return app


def test_cli_refuses_both_directions(tmp_path):
    from typer.testing import CliRunner

    r = CliRunner().invoke(_app(), ["reliability", "--below", "8", "--above", "12"])
    assert r.exit_code == 2 and "not both" in r.output


@pytest.mark.slow
def test_cli_reliability_json_and_files(tmp_path):
    """Every method on the real model, small counts; SORM's Hessian compiled once."""
    import json

    import pandas as pd
    from typer.testing import CliRunner

    study = tmp_path / "s.toml"
    study.write_text(HOWITZER_STUDY)
    out = tmp_path / "rel"
    args = ["reliability", str(study), "--below", "10", "--mc", "2000", "--is", "500"]
    args += ["--subset", "200", "--nais", "200", "--nais-final", "400"]
    r = CliRunner().invoke(_app(), [*args, "--out", str(out), "--format", "csv", "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    (row,) = data["thresholds"]
    assert row["form"]["converged"] and row["mc"]["n_ok"] + row["mc"]["n_failed"] == 2000
    assert row["form"]["p"] == pytest.approx(special.ndtr(-row["form"]["beta"]), rel=1e-12)
    assert row["recommended"] == "nais" and row["nais"]["regions_found"] >= 1
    point = row["sorm"]["points"][0]
    assert len(point["curvatures"]) == 1 and math.isfinite(point["p_breitung"])
    table = pd.read_csv(out / "reliability.csv")
    assert list(table["method"]) == ["MC", "FORM", "IS", "FORM-multi", "SORM", "subset", "NAIS"]
    assert (out / "reliability.png").stat().st_size > 0
    assert (out / "reliability_regions.csv").stat().st_size > 0
    assert "P(MLRF < 10 Hz) = " in assert_recorded(out, "reliability").headline
    assert data["solver_calls"] == int(table["solver_calls"].sum())  # one threshold: no sharing


def test_transform_hessian_against_richardson_differences():
    """H_u of f(x) = a^2 b + a c + c^2 through uniform / lognormal / triangular marginals and a
    copula, against central differences of the exact grad_u at steps h and h/2: their
    difference estimates the O(h^2) error of the finer one (Richardson)."""
    r = np.array([[1.0, 0.3, 0.1], [0.3, 1.0, -0.2], [0.1, -0.2, 1.0]])
    vps = [
        _vp("a", "uniform", low=1.0, high=3.0),
        _vp("b", "lognormal", median=2.0, sigma=0.4),
        _vp("c", "triangular", low=0.0, mode=1.0, high=4.0),
    ]
    t = NatafTransform.from_inputs(vps, r)

    def f_grad_hess(x):
        a, b, c = x
        g = np.array([2 * a * b + c, a * a, a + 2 * c])
        h = np.array([[2 * b, 2 * a, 1.0], [2 * a, 0.0, 0.0], [1.0, 0.0, 2.0]])
        return g, h

    def grad_u(u):
        x = t.x_of_u(u[None, :])[0]
        return t.grad_u(u[None, :], f_grad_hess(x)[0][None, :])[0]

    u0 = np.array([0.3, -0.4, 0.2])
    x0 = t.x_of_u(u0[None, :])[0]
    g, h = f_grad_hess(x0)
    exact = t.hessian_u(u0, g, h)

    def fd(step):
        return np.column_stack(
            [(grad_u(u0 + step * e) - grad_u(u0 - step * e)) / (2 * step) for e in np.eye(3)]
        )

    coarse, fine = fd(1e-3), fd(5e-4)
    err = np.abs(coarse - fine) / 3.0  # the O(h^2) error of the finer difference
    scale = np.abs(fine).max()
    np.testing.assert_array_less(np.abs(exact - fine), 4 * err + 1e-8 * scale)
    np.testing.assert_allclose(exact, exact.T, atol=1e-12 * scale)


@pytest.mark.slow
def test_mlrf_hessian_of_the_model_against_its_own_gradient():
    """The exact MLRF Hessian in x at the nominal design: symmetric, its gradient the
    evaluator's exact one, and the derivative of that gradient by Richardson differences."""
    from jaxvib.analysis.reliability.hessian import MlrfHessian
    from jaxvib.evaluate import BatchEvaluator
    from jaxvib.study import parse_study_text

    study = parse_study_text(HOWITZER_STUDY, source="test")
    ev = BatchEvaluator(study, batch_size=4)
    x0 = np.array([v.mean() for v in study.varied])
    out = ev({n: np.array([x0[j]]) for j, n in enumerate(study.varied_names)})
    index = int(out["mlrf_mode"][0])
    hess = MlrfHessian(study)
    f, g, h = hess(x0, index)
    assert f == pytest.approx(out["mlrf_hz"][0], rel=1e-12)
    # compared as x_j df/dx_j (Hz): a component that is zero up to round-off (m_dv here) has
    # no relative accuracy, its absolute one is a few eps f
    ref = out.gradient_of(study.varied_names)[0]
    tiny = 64 * EPS * f
    np.testing.assert_allclose(g * x0, ref * x0, rtol=1e-9, atol=tiny)
    hs = h * np.outer(x0, x0)
    np.testing.assert_allclose(hs, hs.T, rtol=1e-10, atol=tiny)

    def fd(rel):
        cols = []
        for j in range(len(x0)):
            step = rel * x0[j]
            e = np.zeros(len(x0))
            e[j] = step
            cols.append((hess(x0 + e, index)[1] - hess(x0 - e, index)[1]) / (2 * step))
        return np.column_stack(cols)

    scale = np.outer(x0, x0)
    coarse, fine = fd(2e-3) * scale, fd(1e-3) * scale
    err = np.abs(coarse - fine) / 3.0
    # + the round-off of a difference of gradients at relative step 1e-3: ~ eps f / 1e-3
    np.testing.assert_array_less(np.abs(hs - fine), 4 * err + 1e3 * tiny)


def test_correlated_lognormal_product_is_exact_through_the_nataf_map():
    """Gaussian copula rho on two lognormals: ln(x1 x2) ~ N(ln m1 m2, s1^2 + s2^2 + 2 rho s1 s2)."""
    m1, s1, m2, s2, c, rho = 2.0, 0.3, 5.0, 0.2, 25.0, 0.6
    r = np.array([[1.0, rho], [rho, 1.0]])
    vps = [_vp("a", "lognormal", median=m1, sigma=s1), _vp("b", "lognormal", median=m2, sigma=s2)]
    t = NatafTransform.from_inputs(vps, r)

    def fn(u):
        x = t.x_of_u(u)
        return c - x[:, 0] * x[:, 1], t.grad_u(u, -np.column_stack([x[:, 1], x[:, 0]]))

    beta = (math.log(c) - math.log(m1 * m2)) / math.sqrt(s1**2 + s2**2 + 2 * rho * s1 * s2)
    res = form_ihlrf(_counted(fn), 2)
    gnorm = np.linalg.norm(fn(res.u_star[None, :])[1])
    assert res.converged and abs(res.beta - beta) <= abs(res.g_star) / gnorm + 64 * EPS * beta
    imp = importance_sampling(_counted(fn), res.u_star, 4000, seed=9)
    assert abs(imp.p - special.ndtr(-beta)) <= 4.5 * imp.se


def test_study_correlation_is_used_by_the_problem():
    """The problem's transform takes study.correlation (no solve: a stub evaluator)."""
    from jaxvib.study import parse_study_text

    text = HOWITZER_STUDY + '[correlation]\n"K_t,m_dv" = 0.5\n'
    study = parse_study_text(text, source="test")

    class Stub:
        batch = 64

        def __call__(self, x):  # MLRF = K_t / 1e4 + m_dv / 100 (a linear response)
            n = len(x["K_t"])
            return EvaluatedRows(
                {
                    "mlrf_hz": x["K_t"] / 1e4 + x["m_dv"] / 100.0,
                    "status": np.zeros(n, dtype=np.int8),
                },
                gradient=np.tile([1e-4, 1e-2], (n, 1)),
                gradient_names=("K_t", "m_dv"),
            )

    prob = ReliabilityProblem(study, evaluator=Stub())
    assert prob.transform.chol is not None
    values, _, _ = prob.monte_carlo_values(20000, 1)
    k_t = values - 0.0  # MLRF values; check the copula through their variance
    vk, vm = (study.varied[0].variance() / 1e8, study.varied[1].variance() / 1e4)
    # Var(a + b) = Var a + Var b + 2 cov; cov > 0 for rho = 0.5 (independent: 2 cov = 0)
    assert np.var(k_t) > vk + vm + 0.5 * np.sqrt(vk * vm)


def test_failed_solves_are_stepped_back_in_form_and_left_out_of_is():
    calls = []

    def g(u):  # linear, beta = 3; the first trial step (call 2) "fails to solve"
        calls.append(len(u))
        ok = np.ones(len(u), dtype=bool)
        if len(calls) == 2:
            ok[:] = False
        return 3.0 - u[:, 0], np.tile([-1.0, 0.0], (len(u), 1)), ok

    res = form_ihlrf(g, 2)
    assert res.converged and res.beta == pytest.approx(3.0, rel=1e-12)
    assert res.solver_calls == sum(calls) and res.history[1][3] == 0.5  # halved, then on

    def g_is(u):  # every 10th point fails
        ok = np.arange(len(u)) % 10 != 0
        return 3.0 - u[:, 0], np.zeros_like(u), ok

    imp = importance_sampling(g_is, np.array([3.0, 0.0]), 4000, seed=1)  # one batch
    assert imp.n_failed == 400 and imp.n_ok == 3600
    assert abs(imp.p - special.ndtr(-3.0)) <= 4.5 * imp.se


TWO_REGION_STUDY = (
    """
[study]
formulation = "paper"
rule = "paper-number"
design = "mc"
n_samples = 100
seed = 7
"""
    + INPUTS
)
B1, B2 = 2.6, 2.9  # the stub's failure set {MLRF < 0}: z1 < -B1 or z2 < -B2


class TwoRegionStub:
    """MLRF = min(B1 + z1, B2 + z2) with z_i = Phi^-1(F_i(x_i)): two failure regions (soft
    K_t, light m_dv) of exactly known P; its exact gradient dz/dx = f(x) / phi(z)."""

    batch = 256

    def __init__(self, study):
        self.dists = [v.dist for v in study.varied]
        self.names = study.varied_names

    def __call__(self, x):
        xs = [np.asarray(x[n], dtype=np.float64) for n in self.names]
        z = [special.ndtri(d.cdf(v)) for d, v in zip(self.dists, xs, strict=True)]
        dz = [d.pdf(v) / stats.norm.pdf(zz) for d, v, zz in zip(self.dists, xs, z, strict=True)]
        first = B1 + z[0] <= B2 + z[1]
        n = len(xs[0])
        return EvaluatedRows(
            {
                "mlrf_hz": np.minimum(B1 + z[0], B2 + z[1]),
                "mlrf_mode": np.zeros(n, dtype=np.int32),
                "status": np.zeros(n, dtype=np.int8),
            },
            gradient=np.column_stack([np.where(first, dz[0], 0.0), np.where(first, 0.0, dz[1])]),
            gradient_names=("K_t", "m_dv"),
        )


def _two_region_problem():
    from jaxvib.study import parse_study_text

    study = parse_study_text(TWO_REGION_STUDY, source="test")
    return study, ReliabilityProblem(study, evaluator=TwoRegionStub(study))


def test_every_method_side_by_side_on_two_regions_through_the_study_layer():
    import json

    from jaxvib.cli.common import strict_json
    from jaxvib.report.reliability import method_rows, reliability_lines
    from jaxvib.report.reliability.to_json import reliability_json

    study, prob = _two_region_problem()
    q1, q2 = special.ndtr(-B1), special.ndtr(-B2)
    exact = q1 + q2 - q1 * q2
    res = reliability(study, thresholds=[0.0], n_mc=4000, with_sorm=False, problem=prob)
    (r,) = res.rows
    assert r.recommended is r.nais and r.nais.regions_found == 2
    assert r.subset.regions_found == 2
    # each interval is a 95 % one: a miss beyond 4.5 standard errors has probability < 1e-5
    assert abs(r.nais.p - exact) <= 4.5 * r.nais.se
    assert r.subset.ci_bound[0] <= exact <= r.subset.ci_bound[1]
    assert r.multi_form.regions_found == 2 and r.multi_form.p == pytest.approx(exact, rel=1e-6)
    assert r.form.p < 0.8 * exact and r.importance.regions_found == 1
    assert "one design point" in r.importance.warnings[0]
    # the regions in x: the soft-K_t region first (it holds the larger share)
    low_kt = r.regions_x[0]["K_t"] < r.regions_x[1]["K_t"]
    assert low_kt and r.nais.regions[0].share > 0.5
    names = [row["method"] for row in method_rows(res)]
    assert names == ["MC", "FORM", "IS", "FORM-multi", "subset", "NAIS"]
    text = "\n".join(reliability_lines(res))
    assert "recommended: nais; nais found 2 failure regions" in text and "one design point" in text
    data = json.loads(json.dumps(strict_json(reliability_json(res)), allow_nan=False))
    item = data["thresholds"][0]
    assert item["recommended"] == "nais" and len(item["form_multi"]["points"]) == 2
    calls = (
        r.mc.solver_calls + r.form.solver_calls + r.importance.solver_calls
        + r.subset.solver_calls + r.nais.solver_calls + r.multi_form.solver_calls
    )  # fmt: skip
    assert data["solver_calls"] == calls == prob.solver_calls


def test_target_threshold_comes_from_a_sample_independent_of_the_estimate():
    from jaxvib.analysis.reliability.study import SELECT_SEED_OFFSET

    study, prob = _two_region_problem()
    n = 5000
    res = reliability(
        study, targets=[0.02], n_mc=n, n_is=0, n_subset=0, n_nais=0, with_sorm=False,
        problem=prob,
    )  # fmt: skip
    (r,) = res.rows
    picked, _, _ = ReliabilityProblem(study, evaluator=TwoRegionStub(study)).monte_carlo_values(
        n, study.seed + SELECT_SEED_OFFSET
    )
    assert r.chosen_by == "mc-quantile" and r.threshold == np.quantile(picked, 0.02)
    # the estimating sample is another one: its count at F is not the target's by construction
    assert r.mc.count != round(0.02 * n) and res.selection_calls == n
    assert not np.isin(res.mc_values, picked).any()


def test_bad_sample_counts_are_refused_before_any_solve():
    study, prob = _two_region_problem()
    with pytest.raises(ValueError, match="n_subset"):
        reliability(study, thresholds=[0.0], n_subset=15, problem=prob)
    with pytest.raises(ValueError, match="n_nais"):
        reliability(study, thresholds=[0.0], n_nais=-1, problem=prob)
    assert prob.solver_calls == 0
