"""DGSM, Sobol-Kucherenko bounds and linear shares against closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from jaxvib.estimators.dgsm import dgsm, poincare_constant

PI = np.pi
A, B = 7.0, 0.1
# nu_i = E[(df/dx_i)^2] of Ishigami for x ~ U(-pi, pi)^3:
#   nu1 = E[cos^2 x1] E[(1 + b x3^4)^2] = (1 + 2b pi^4/5 + b^2 pi^8/9) / 2
#   nu2 = E[(a sin 2 x2)^2] = a^2 / 2,   nu3 = E[(4 b x3^3 sin x1)^2] = 8 b^2 pi^6 / 7
NU_EXACT = np.array(
    [0.5 * (1 + 2 * B * PI**4 / 5 + B**2 * PI**8 / 9), A**2 / 2, 8 * B**2 * PI**6 / 7]
)
ISHIGAMI_VAR = A**2 / 8 + B * PI**4 / 5 + B**2 * PI**8 / 18 + 0.5
ISHIGAMI_ST = np.array([0.5576, 0.4424, 0.2437])


def ishigami_grad(x):
    return np.column_stack(
        [
            np.cos(x[:, 0]) * (1 + B * x[:, 2] ** 4),
            A * np.sin(2 * x[:, 1]),
            4 * B * x[:, 2] ** 3 * np.sin(x[:, 0]),
        ]
    )


def test_analytic_values_are_the_quoted_ones():
    np.testing.assert_allclose(NU_EXACT, [7.7196, 24.5, 10.9873], atol=1e-4)


def test_ishigami_dgsm_against_analytic():
    x = np.random.default_rng(7).uniform(-PI, PI, size=(2**16, 3))
    c = poincare_constant("uniform", (2 * PI) ** 2 / 12, {})
    assert c == pytest.approx(4.0)  # (b - a)^2 / pi^2 = (2 pi)^2 / pi^2
    res = dgsm(
        ishigami_grad(x),
        input_variances=[PI**2 / 3] * 3,
        poincare=[c] * 3,
        output_variance=ISHIGAMI_VAR,
    )
    # Monte-Carlo mean of g^2: the exact value lies within 4 standard errors (the s.e. is
    # estimated from the same sample; a wrong gradient or normalisation is off by far more)
    assert np.all(np.abs(res.nu - NU_EXACT) < 4 * res.nu_se), (res.nu, res.nu_se)
    assert np.all(res.nu_se / NU_EXACT < 0.02)
    # the Sobol-Kucherenko bound is an upper bound on the exact total indices
    assert np.all(res.bound >= ISHIGAMI_ST)
    np.testing.assert_allclose(res.bound, 4 * NU_EXACT / ISHIGAMI_VAR, rtol=0.03)
    # Ishigami is odd/periodic in every input: the mean slopes vanish, so do the linear shares
    assert np.all(res.linear_share < 1e-3)


def test_linear_function_shares_and_bounds():
    # f = 2 x1 - 3 x2 with x1 ~ U(0, 4), x2 ~ N(1, 0.5^2): Var f = 4 * 16/12 + 9 * 0.25
    rng = np.random.default_rng(0)
    n = 1000
    g = np.tile([2.0, -3.0], (n, 1))
    var_x = np.array([16.0 / 12.0, 0.25])
    var_f = 4 * var_x[0] + 9 * var_x[1]
    c = [poincare_constant("uniform", var_x[0], {}), poincare_constant("normal", 0.25, {})]
    assert c[0] == pytest.approx(16.0 / PI**2)
    res = dgsm(g + 0 * rng.random((n, 2)), input_variances=var_x, poincare=c, output_variance=var_f)
    shares = np.array([4 * var_x[0], 9 * var_x[1]]) / var_f  # = S_i = ST_i of a linear f
    np.testing.assert_allclose(res.linear_share, shares, rtol=1e-14)
    np.testing.assert_allclose(res.bound, shares * [12 / PI**2, 1.0], rtol=1e-14)


def test_unknown_constant_and_failed_rows():
    assert np.isnan(poincare_constant("triangular", 1.0, {}))
    assert poincare_constant("truncnormal", 0.5, {"sd": 2.0}) == 4.0
    g = np.array([[1.0, 2.0], [np.nan, 1.0], [3.0, 0.0]])
    res = dgsm(g, input_variances=[1, 1], poincare=[1, np.nan], output_variance=2.0)
    assert res.n == 2 and res.n_dropped == 1
    np.testing.assert_allclose(res.nu, [5.0, 2.0])
    assert np.isnan(res.bound[1])
    with pytest.raises(ValueError, match="output variance"):
        dgsm(g, input_variances=[1, 1], poincare=[1, 1], output_variance=0.0)
