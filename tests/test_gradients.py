"""MLRF derivatives by autodiff against central finite differences of an independent solve.

The reference is scipy.linalg.eigh on the independently built matrices (reference_matrices),
at p +- h with the mode index held at the one the rule selects at p. No tolerance is a
constant: each comes from an error estimate of the finite difference itself,

- truncation, from two step sizes: a central difference's error scales with h^2, so
  d(h) - d(h/2) = 3 e(h/2) estimates the error of the finer one;
- round-off, from the eigensolver's backward error: each computed eigenvalue is off by up to
  c n eps lambda_max, so a frequency by that over 8 pi^2 f (reference_matrices.roundoff_hz) and
  the difference quotient by twice that over 2h. For a 0.4 Hz mode beside a 43 Hz one this is
  ~1e-3 of the derivative at h = 1e-6 relative, which is why a fixed 1e-5 failed on another
  CPU (issue 10.0).

Agreement is required within twice the sum of the two.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference_matrices as ref

from jaxvib import make_evaluator, parse_rule
from jaxvib.core.modal import generalized_eigh
from jaxvib.core.selection import bind

RULES = ("lowest", "mode:18", "share:rear_tyres>=0.5", "mac:share:rear_tyres>=0.5",
         "share:ph_Tg>=0.3")  # fmt: skip
PARAMS = ("K_t", "m_t", "K_SB", "K_SF", "m_dv", "I_ZTg", "psi_tR", "zeta_fp", "b_dvL", "K_o")


def _scipy_freq(p, formulation, index):
    return ref.frequencies(p, formulation)[index]


def _central(p, name, h, formulation, index):
    plus = _scipy_freq(dict(p, **{name: p[name] + h}), formulation, index)
    minus = _scipy_freq(dict(p, **{name: p[name] - h}), formulation, index)
    return (plus - minus) / (2 * h)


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


@pytest.mark.slow
@pytest.mark.parametrize("formulation", ["paper", "absolute"])
@pytest.mark.parametrize("rule", RULES)
def test_mlrf_gradient_matches_finite_differences(evaluators, nominal, formulation, rule):
    p = {k: jnp.float64(v) for k, v in nominal.items()}
    x = {n: p[n] for n in PARAMS}
    out = evaluators[formulation, rule](x, p)
    assert int(out["status"]) == 0
    index = int(out["mlrf_mode"])
    f0 = _scipy_freq(nominal, formulation, index)
    rounding = ref.roundoff_hz(nominal, formulation, f0)
    assert abs(float(out["mlrf_hz"]) - f0) <= 2 * rounding
    for name in PARAMS:
        h = 1e-6 * nominal[name]
        coarse = _central(nominal, name, h, formulation, index)
        fine = _central(nominal, name, h / 2, formulation, index)
        bound = abs(coarse - fine) / 3 + 2 * rounding / h
        ad = float(out["grad"][name])
        assert np.isfinite(ad)
        assert abs(ad - fine) <= 2 * bound, (name, ad, fine, bound)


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
