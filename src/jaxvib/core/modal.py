"""The generalized eigenproblem K x = w^2 M x (paper eq. 7): frequencies, shapes, energy shares.

Solved by Cholesky reduction (M = L L^T, A = L^-1 K L^-T, A y = w^2 y, x = L^-T y), so the
shapes come out M-normalised (x^T M x = 1). The eigenvalues carry an exact derivative rule,
d lambda_i = x_i^T (dK - lambda_i dM) x_i, that needs no eigenvector derivative: it stays
finite and correct when two modes are nearly degenerate (mirror-image pairs), where
differentiating through ``eigh``'s eigenvectors gives huge or NaN values. The shapes are
returned without a derivative (their tangent is zero by construction; see ``generalized_eigh``).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular

from jaxvib.core.assemble import mass_stiffness
from jaxvib.jaxsetup import configure
from jaxvib.models import Model

# Two modes whose frequencies differ by less than this (relative) form a cluster whose
# eigenvalues are treated as repeated: below it the eigenvalue's first-order expansion holds
# only for relative steps < 1e-6, and LAPACK's eigenvectors inside the cluster rotate by up
# to eps * lambda_max / (gap * lambda) (about 1e-6 for a spectrum spanning 1e4 in lambda), so
# a plain Rayleigh-quotient gradient would depend on the basis picked.
CLUSTER_RTOL = 1e-6


class NotPositiveDefiniteError(ValueError):
    """The mass matrix is not positive definite, so the eigenproblem has no physical meaning."""


@partial(jax.custom_jvp, nondiff_argnums=(2,))
def generalized_eigh(
    m: jnp.ndarray, k: jnp.ndarray, diagonal: bool = False
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Eigenvalues (ascending, (n,)) and M-normalised eigenvectors (columns, (n, n)) of (K, M).

    ``diagonal`` (static) says M is diagonal by construction (``Model.diagonal_mass``): the
    reduction is then the scaling A = D^-1/2 K D^-1/2, exact, instead of a Cholesky factor and
    its inverse. A mass matrix that is not positive definite gives NaN; :class:`Modes` ``.ok``
    is False then, and :func:`check_mass_matrix` names it.
    """
    if diagonal:
        scale, a = diagonal_reduction(m, k)
        lam, y = jnp.linalg.eigh(a)
        return lam, scale[:, None] * y
    chol = jnp.linalg.cholesky(m)
    # L^-1 formed once: two matrix products replace three triangular solves; the extra
    # rounding of the explicit inverse is a few n eps cond(L), inside the eigensolve's own
    # backward error.
    linv = solve_triangular(chol, jnp.eye(m.shape[-1], dtype=m.dtype), lower=True)
    a = linv @ k @ linv.T
    a = 0.5 * (a + a.T)
    lam, y = jnp.linalg.eigh(a)
    x = linv.T @ y
    return lam, x


def diagonal_reduction(m, k):
    """(D^-1/2 as a vector, A = D^-1/2 K D^-1/2 symmetrised) for a diagonal M = D: exact, and
    K x = lambda M x becomes A y = lambda y with x = D^-1/2 y."""
    scale = 1.0 / jnp.sqrt(jnp.diagonal(m))
    a = k * scale[:, None] * scale[None, :]
    return scale, 0.5 * (a + a.T)


@generalized_eigh.defjvp
def _generalized_eigh_jvp(diagonal, primals, tangents):
    m, k = primals
    dm, dk = tangents
    lam, x = generalized_eigh(m, k, diagonal)
    x = jax.lax.stop_gradient(x)
    # d lambda_i = x_i^T (dK - lambda_i dM) x_i for M-normalised x_i (first-order perturbation).
    dlam = jnp.einsum("ji,jk,ki->i", x, dk, x) - lam * jnp.einsum("ji,jk,ki->i", x, dm, x)
    # Eigenvector tangents are declared zero: nothing in jaxvib differentiates a mode shape,
    # and the true ones diverge at degeneracies. Do not differentiate the shapes.
    return (lam, x), (dlam, jnp.zeros_like(x))


def frequencies_hz(eigenvalues: jnp.ndarray) -> jnp.ndarray:
    """f = w / 2 pi in Hz; a negative eigenvalue (an unstable mode) gives a negative number."""
    return jnp.sign(eigenvalues) * jnp.sqrt(jnp.abs(eigenvalues)) / (2.0 * jnp.pi)


class Modes(NamedTuple):
    """Modal solution of one design; index j runs over modes in ascending frequency.

    eigenvalues: (n,) w^2 in rad^2/s^2. frequencies_hz: (n,). shapes: (n_dof, n) M-normalised
    columns. dof_shares: (n_dof, n) x_ij (M x_j)_i, each column sums to 1 (entries may be
    slightly negative when M is not diagonal). body_shares: (n_body, n) each body's share of the
    mode's kinetic energy, >= 0, columns sum to 1. ok: every eigenvalue is finite (False when
    M is not positive definite, or a parameter is NaN).
    """

    eigenvalues: jnp.ndarray
    frequencies_hz: jnp.ndarray
    shapes: jnp.ndarray
    dof_shares: jnp.ndarray
    body_shares: jnp.ndarray
    ok: jnp.ndarray


def body_shares(model: Model, p: Mapping, shapes: jnp.ndarray, *, formulation: str):
    """Each body's share (n_body, n_modes) of the kinetic energy of M-normalised ``shapes``."""
    terms = jax.vmap(lambda x: model.kinetic_terms(x, p, formulation), in_axes=1, out_axes=1)
    energy = terms(shapes)
    return energy / jnp.sum(energy, axis=0, keepdims=True)


def modes_from_matrices(
    model: Model, p: Mapping, m, k, *, formulation: str, shares: bool = True
) -> Modes:
    """Solve (eq. 7) one design whose (M, K) are already assembled. Pure and jittable.
    ``shares=False`` leaves ``dof_shares`` and ``body_shares`` None, for a caller that reads
    none of them (they are a third of the program to trace)."""
    lam, x = generalized_eigh(m, k, formulation in model.diagonal_mass)
    xs = jax.lax.stop_gradient(x)
    dof = bodies = None
    if shares:
        dof = xs * (jax.lax.stop_gradient(m) @ xs)
        bodies = body_shares(model, jax.lax.stop_gradient(p), xs, formulation=formulation)
    return Modes(
        eigenvalues=lam,
        frequencies_hz=frequencies_hz(lam),
        shapes=xs,
        dof_shares=dof,
        body_shares=bodies,
        ok=jnp.all(jnp.isfinite(lam)),
    )


def assemble_and_solve(model: Model, p: Mapping, *, formulation: str, shares: bool = True):
    """(M, K, Modes) of one design: assemble (eq. 6) and solve (eq. 7); the one place both
    steps are chained (``shares``: see :func:`modes_from_matrices`). Pure: jits, vmaps,
    differentiates."""
    m, k = mass_stiffness(model, p, formulation=formulation)
    return m, k, modes_from_matrices(model, p, m, k, formulation=formulation, shares=shares)


def solve_modes(model: Model, p: Mapping, *, formulation: str) -> Modes:
    """Assemble (eq. 6) and solve (eq. 7) one design. Pure: jits, vmaps, differentiates."""
    configure()
    return assemble_and_solve(model, p, formulation=formulation)[2]


# Relative round-off of a Cholesky-reduced symmetric eigensolve: its backward error is a
# modest multiple of n eps ||A||, so quantities below ROUNDOFF_FACTOR * n * eps relative to the
# largest are not resolved.
ROUNDOFF_FACTOR = 10.0


def roundoff_tolerance(n_dof: int) -> float:
    """``ROUNDOFF_FACTOR * n * eps``: relative size below which an eigenvalue, or a mass
    matrix's Cholesky pivot, is round-off."""
    return ROUNDOFF_FACTOR * n_dof * float(np.finfo(np.float64).eps)


def mass_pivot_ratio(m: jnp.ndarray, diagonal: bool = False) -> jnp.ndarray:
    """min_i L_ii^2 / max_i M_ii for M = L L^T: the one verdict on M (:func:`mass_resolved`).

    NaN where M has no Cholesky factor. Each pivot L_ii^2 is the Schur complement of M's
    leading block, M's own measure of how far its i-th DOF's mass is from being carried by the
    others; at or below round-off relative to the largest diagonal entry, M is singular in
    float64 and every frequency computed from it is noise. For a diagonal M (``diagonal``,
    static) the pivots are its diagonal. Pure, jittable.
    """
    if diagonal:
        pivots = jnp.diagonal(m, axis1=-2, axis2=-1)
        pivots = jnp.where(pivots > 0, pivots, jnp.nan)  # no Cholesky factor: NaN as below
    else:
        pivots = jnp.diagonal(jnp.linalg.cholesky(m), axis1=-2, axis2=-1) ** 2
    return jnp.min(pivots, axis=-1) / jnp.max(jnp.abs(jnp.diagonal(m, axis1=-2, axis2=-1)), -1)


def mass_resolved(m: jnp.ndarray, diagonal: bool = False) -> jnp.ndarray:
    """Whether M is positive definite beyond round-off: its :func:`mass_pivot_ratio` is
    finite and above :func:`roundoff_tolerance`. The evaluator and :func:`check_mass_matrix`
    both decide by it, so a design gets one verdict in every path."""
    ratio = mass_pivot_ratio(m, diagonal)
    return jnp.isfinite(ratio) & (ratio > roundoff_tolerance(m.shape[-1]))


def check_mass_matrix(m, *, where: str = "mass matrix", diagonal: bool = False) -> None:
    """Raise :class:`NotPositiveDefiniteError` if M is not positive definite beyond round-off
    (:func:`mass_resolved`), naming its smallest eigenvalue and pivot ratio."""
    m = np.asarray(m, dtype=np.float64)
    if not bool(mass_resolved(jnp.asarray(m), diagonal)):
        sym = 0.5 * (m + m.T)
        smallest = float(np.linalg.eigvalsh(sym)[0]) if np.all(np.isfinite(sym)) else np.nan
        ratio = float(mass_pivot_ratio(jnp.asarray(m), diagonal))
        raise NotPositiveDefiniteError(
            f"{where} is not positive definite beyond round-off: smallest eigenvalue "
            f"{smallest:.6g}, smallest Cholesky pivot / largest diagonal {ratio:.3g} (needs > "
            f"{roundoff_tolerance(m.shape[-1]):.3g}); check the masses and inertias (and, for "
            "the paper formulation, the block distances)"
        )


# A mode is named by its leading DOF alone when that DOF holds at least LABEL_LEAD of the
# energy or the runner-up no more than LABEL_SECOND; otherwise by both.
LABEL_LEAD = 0.5
LABEL_SECOND = 0.15


def names_second(share_first, share_second):
    """Whether a label names the second DOF too (works on scalars and numpy arrays)."""
    return (np.asarray(share_first) < LABEL_LEAD) & (np.asarray(share_second) > LABEL_SECOND)


def label_from_top(model: Model, first: int, second: int, share_first, share_second) -> str:
    """A mode's name from its two largest DOF energy shares ("body pitch", "wheels hop").

    The first DOF names the mode; a second DOF is added ("+ ...") when the first holds less
    than half of the energy and the second more than 15 %. When both DOFs belong to bodies of
    the model's ``label_groups`` the mode is named by the group ("<group> hop"): inside a
    near-degenerate cluster which single body leads is decided by rounding, not by physics.
    """
    if not names_second(share_first, share_second):
        return model.dof_labels[first]
    bodies = model.body_of_dof[first], model.body_of_dof[second]
    if all(b in model.label_groups for b in bodies):
        groups = {model.label_groups[b] for b in bodies}
        return " + ".join(sorted(groups)) + " hop"
    return f"{model.dof_labels[first]} + {model.dof_labels[second]}"


def mode_label(model: Model, dof_shares: np.ndarray) -> str:
    """A readable name for one mode from its DOF energy shares (see :func:`label_from_top`)."""
    shares = np.asarray(dof_shares)
    first, second = np.argsort(-shares)[:2]
    return label_from_top(model, int(first), int(second), shares[first], shares[second])


def mode_labels(model: Model, modes: Modes) -> list[str]:
    """Labels of every mode of one solved design, in ascending frequency."""
    shares = np.asarray(modes.dof_shares)
    return [mode_label(model, shares[:, j]) for j in range(shares.shape[1])]
