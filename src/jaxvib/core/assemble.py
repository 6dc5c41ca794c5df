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

    Forward-over-forward (``jacfwd(jacfwd)``) rather than ``jax.hessian``'s forward-over-reverse:
    both give the exact Hessian, and for inputs this short the forward-only program is the
    faster one to run and to compile (``benchmarks/throughput.py`` times the assembly stage).
    """
    model.check_formulation(formulation)
    zero = jnp.zeros(model.n_dof, dtype=jnp.result_type(float))

    def kinetic(qd):
        return jnp.sum(model.kinetic_terms(qd, p, formulation))

    def potential(q):
        return model.potential(q, p)

    m = jax.jacfwd(jax.jacfwd(kinetic))(zero)
    k = jax.jacfwd(jax.jacfwd(potential))(zero)
    # Not symmetrized: forward-over-forward Hessians of these sums of products come out
    # exactly symmetric (tests/test_model.py asserts it), and the solver reads one triangle
    # (Cholesky) or symmetrizes itself (eigh).
    return m, k
