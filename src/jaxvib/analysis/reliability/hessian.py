"""The exact Hessian of a study's MLRF with respect to its inputs at one design, for SORM.

The batch evaluator gives the MLRF and its exact gradient, not second derivatives: its
eigensolver (:func:`jaxvib.core.modal.generalized_eigh`) has a custom JVP that declares the mode
shapes' tangents zero (nothing differentiates a shape), so a second derivative through it would
drop the shape term 2 sum_j (x_j^T dA x_i)^2 / (lambda_i - lambda_j). Here the selected mode's
frequency is rebuilt from the same assembly (:func:`jaxvib.core.assemble.mass_stiffness` at the
study's parameters with the inputs applied as the evaluator applies them) and the symmetric
reduced problem L^-1 K L^-T (M = L L^T) solved by ``jnp.linalg.eigh``, whose JVP carries the
eigenvector tangents, so ``jax.hessian`` of f_i = sqrt(lambda_i) / (2 pi) is exact. The mode
index i is the one the study's rule selected at that design (the evaluator's ``mlrf_mode``):
the Hessian is that of the selected branch, and is not defined where the frequency is repeated
(``mlrf_cluster`` > 1), which the result reports.
"""

from __future__ import annotations

import numpy as np

from jaxvib.models import apply_inputs, get_model
from jaxvib.study import Study


class MlrfHessian:
    """``(f, grad_x f, H_x f)`` of mode ``index`` of a study at inputs x (d,), compiled once."""

    def __init__(self, study: Study):
        import jax
        import jax.numpy as jnp

        from jaxvib.core.assemble import mass_stiffness

        model = get_model(study.model)
        names = tuple(study.varied_names)
        targets = study.inputs
        formulation = study.formulation
        self.names = names
        self._p = {k: jnp.asarray(float(v), dtype=jnp.float64) for k, v in study.parameters.items()}

        def frequency(xv, index, p):
            full = apply_inputs(targets, dict(zip(names, xv, strict=True)), p)
            m, k = mass_stiffness(model, full, formulation=formulation)
            chol = jnp.linalg.cholesky(m)
            linv = jax.scipy.linalg.solve_triangular(chol, jnp.eye(m.shape[0]), lower=True)
            a = linv @ k @ linv.T
            lam = jnp.linalg.eigh(0.5 * (a + a.T))[0]
            return jnp.sqrt(lam[index]) / (2.0 * jnp.pi)

        def all_three(xv, index, p):
            return (
                frequency(xv, index, p),
                jax.grad(frequency)(xv, index, p),
                jax.hessian(frequency)(xv, index, p),
            )

        self._fn = jax.jit(all_three)

    def __call__(self, x: np.ndarray, index: int) -> tuple[float, np.ndarray, np.ndarray]:
        import jax.numpy as jnp

        f, g, h = self._fn(jnp.asarray(x, dtype=jnp.float64), jnp.int32(index), self._p)
        return float(f), np.asarray(g), np.asarray(h)
