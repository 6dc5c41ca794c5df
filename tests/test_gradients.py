"""MLRF derivatives by autodiff against central finite differences of an independent solve.

The reference is scipy.linalg.eigh on the independently built matrices (reference_matrices),
at p*(1 +- h) with the mode index held at the one the rule selects at p. Step h = 1e-6
(relative): the central-difference truncation error scales with h^2 times the third derivative,
which near the closest crossing (modes 18/19 of the paper formulation are 1e-4 apart in
frequency) is about (h/gap)^2 ~ 1e-4 of the derivative at h = 1e-6 for a direct coupling, and
far less for these parameters. The rounding error of the reference is the eigensolver's
relative error on the eigenvalue (~1e-13 for the 0.25 Hz tank modes, whose eigenvalue is 1e-4
of the largest) divided by h: ~1e-7 in elasticity units (d ln f / d ln p). Agreement is
required to 1e-5 relative in elasticity units, plus that 2e-7 rounding floor.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference_matrices as ref
import scipy.linalg as sla

from jaxvib import bind, generalized_eigh, make_evaluator, parse_rule

RULES = ("lowest", "mode:18", "share:rear_tyres>=0.5", "mac:share:rear_tyres>=0.5",
         "share:ph_Tg>=0.3")  # fmt: skip
PARAMS = ("K_t", "m_t", "K_SB", "K_SF", "m_dv", "I_ZTg", "psi_tR", "zeta_fp", "b_dvL", "K_o")


def _scipy_freq(p, formulation, index):
    w = sla.eigh(ref.stiffness(p), ref.mass(p, formulation), eigvals_only=True)
    return np.sqrt(w[index]) / (2 * np.pi)


@pytest.fixture(scope="module")
def evaluators(model, nominal):
    out = {}
    for formulation in ("paper", "absolute"):
        for text in RULES:
            rule = bind(parse_rule(text, model), model, nominal, formulation=formulation)
            fn = make_evaluator(
                model,
                formulation=formulation,
                rule=rule,
                inputs={n: {n: 0.0} for n in PARAMS},
                gradients=True,
            )
            out[formulation, text] = jax.jit(fn)
    return out


@pytest.mark.parametrize("formulation", ["paper", "absolute"])
@pytest.mark.parametrize("rule", RULES)
def test_mlrf_gradient_matches_finite_differences(evaluators, nominal, formulation, rule):
    p = {k: jnp.float64(v) for k, v in nominal.items()}
    x = {n: p[n] for n in PARAMS}
    out = evaluators[formulation, rule](x, p)
    assert int(out["status"]) == 0
    index = int(out["mlrf_mode"])
    f0 = _scipy_freq(nominal, formulation, index)
    np.testing.assert_allclose(float(out["mlrf_hz"]), f0, rtol=1e-10)
    for name in PARAMS:
        h = 1e-6 * nominal[name]
        plus = _scipy_freq(dict(nominal, **{name: nominal[name] + h}), formulation, index)
        minus = _scipy_freq(dict(nominal, **{name: nominal[name] - h}), formulation, index)
        fd = (plus - minus) / (2 * h)
        ad = float(out["grad"][name])
        assert np.isfinite(ad)
        # elasticity scale: |d f / d p| * p / f; compare in those units
        scale = nominal[name] / f0
        assert abs(ad - fd) * scale <= 1e-5 * abs(fd) * scale + 2e-7, (name, ad, fd)


def test_eigenvalue_derivative_finite_at_exact_degeneracy():
    """At an exact double eigenvalue the eigenvectors are not unique (their derivatives are
    NaN through eigh), yet the eigenvalue rule stays finite: for K(t) = K0 + t D with
    K0 = Q diag(1, 2, 2, 3) Q^T, d(lambda_2 + lambda_3)/dt = trace of D on that eigenspace."""
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(4, 4)))
    k0 = q @ np.diag([1.0, 2.0, 2.0, 3.0]) @ q.T
    d = rng.normal(size=(4, 4))
    d = d + d.T
    m = jnp.eye(4)

    def lam(t):
        return generalized_eigh(m, jnp.asarray(k0) + t * jnp.asarray(d))[0]

    jac = np.asarray(jax.jacfwd(lam)(0.0))
    grad_sum = float(jax.grad(lambda t: lam(t)[1] + lam(t)[2])(0.0))
    assert np.all(np.isfinite(jac)) and np.isfinite(grad_sum)
    space = q[:, 1:3]
    np.testing.assert_allclose(grad_sum, np.trace(space.T @ d @ space), rtol=1e-10)
    np.testing.assert_allclose(jac[0], q[:, 0] @ d @ q[:, 0], rtol=1e-10)
