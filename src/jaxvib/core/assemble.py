"""Mass and stiffness matrices as Hessians of the energies, paper eq. (6)."""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp

from jaxvib.models import Model


def mass_stiffness(
    model: Model, p: Mapping, *, formulation: str
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(M, K), each (n, n): M = d2T/dqd dqd (kg, kg m, kg m^2), K = d2V/dq dq (N/m, N, N m).

    Pure in ``p`` (a mapping of scalars), so it jits, vmaps and differentiates. The energies
    are quadratic forms, so their Hessian at zero is exact and independent of the point.

    A model that writes its energies as weighted squares of linear forms (``model.forms``)
    gets them written out, sum_s w_s c_s c_s^T (:meth:`~jaxvib.models.forms.SquaredForms.hessian`);
    any other is differentiated twice, forward over forward (``jacfwd(jacfwd)``), which for
    inputs this short is faster to run and to compile than ``jax.hessian``'s forward over
    reverse. Both are exactly symmetric: the mean of the two triangles is taken.
    """
    model.check_formulation(formulation)
    if model.forms is not None:
        return model.forms.kinetic[formulation].hessian(p), model.forms.potential.hessian(p)
    zero = jnp.zeros(model.n_dof, dtype=jnp.result_type(float))

    def kinetic(qd):
        return jnp.sum(model.kinetic_terms(qd, p, formulation))

    def potential(q):
        return model.potential(q, p)

    m = jax.jacfwd(jax.jacfwd(kinetic))(zero)
    k = jax.jacfwd(jax.jacfwd(potential))(zero)
    # the two orders of differentiation may sum the same products in different orders
    return 0.5 * (m + m.T), 0.5 * (k + k.T)
