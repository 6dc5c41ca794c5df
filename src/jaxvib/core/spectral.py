"""One DOF's row of the spectrum without the eigenvectors: the compliance rules' solve
(:func:`jaxvib.evaluate.one.solve_spectral`) of A = D^-1/2 K D^-1/2 on a diagonal mass.

Tridiagonalise A (LAPACK sytrd, lower) with the rule's DOF permuted to the first row: the
reflectors leave e_1 alone (Q e_1 = e_1), so the DOF's entry of A's eigenvector i is the
first entry of T's eigenvector i. T's eigenvalues come from syevd without vectors (its own
reduction of a tridiagonal matrix does no work; the rest is sterf's root-free QL, no
rotations accumulated). The first entries' squares are the residues of
e_1^T (T - l)^-1 e_1 = 1 / gamma(l) at the eigenvalues, -1 / gamma'(lambda_i), by a pivot
recurrence (O(n) each); the picked mode's eigenvector of T by a twisted factorisation of
T - lambda_i I, then back through the reflectors. Error, as for the full solve:
~ n eps lambda_max / gap for an entry (Davis-Kahan), n eps lambda_max for an eigenvalue.
Where the DOF barely couples to some eigenvector (an antisymmetric mode of a symmetric
design: T splits into blocks) a residue at that block's eigenvalue is O(1) for an entry
that is O(eps); the squares then no longer sum to 1 (``excess``), which the caller checks
(``jaxvib.evaluate.one.solve_spectral``) and hands such a design to the full solve.
"""

from __future__ import annotations

from functools import cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

# The spectral solve's check, in n eps: the DOF's squared entries of all modes sum to 1 (e_d's
# norm); a residue at a mode the DOF barely couples to is O(1) too large, not O(eps). On the
# first 4096 designs of the default studies it is off by at most 155 n eps (howitzer) and 681
# (half-car; experiments/perf/spectral_vs_full.txt): 1e4 leaves an order of magnitude.
SPECTRAL_EXCESS = 1e4


@cache
def spectral_supported(platform: str) -> bool:
    """Whether :func:`eigenvalues_only` runs on ``platform`` (a JAX backend name) with the
    installed jaxlib: it calls jaxlib's CPU LAPACK kernel ``syevd_ffi`` through internals
    (``jaxlib.lapack.prepare_lapack_call``, its attributes ``mode`` and ``uplo``) that
    jaxlib 0.9.2 has and a later one may rename. So: a CPU platform only (no GPU kernel is
    called), the target registered, and a 3 x 3 known answer reproduced; any failure is
    False, and the caller solves in full instead."""
    if platform != "cpu":
        return False
    try:
        from jaxlib import lapack

        target = lapack.build_lapack_fn_target("syevd_ffi", np.dtype(np.float64))
        if target not in {name for name, _, _ in lapack.registrations()["cpu"]}:
            return False
        a = np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 2.0]])
        # run op by op (not a jit, whose cache would skip the Python that reaches jaxlib),
        # and concretely even if called inside a trace
        with jax.ensure_compile_time_eval():
            got = np.asarray(eigenvalues_only(jnp.asarray(a)))
        want = 2.0 - np.sqrt(2.0) * np.array([1.0, 0.0, -1.0])  # 2 - 2 cos(k pi / 4)
        return bool(np.allclose(got, want, rtol=0, atol=1e-14))
    except Exception:  # noqa: BLE001 - any way the internals moved means "not here"
        return False


def eigenvalues_only(a: jnp.ndarray, uplo: str = "L") -> jnp.ndarray:
    """Eigenvalues (ascending; NaN where LAPACK fails) of symmetric ``a`` (..., n, n) by the
    LAPACK ``syevd`` kernel jaxlib registers, called without eigenvectors (jobz = N), where
    ``jnp.linalg.eigvalsh`` lowers to the same kernel with jobz = V and drops them. ``uplo``
    names LAPACK's triangle, the transpose of JAX's (row-major against column-major). CPU
    only, jaxlib internals: check :func:`spectral_supported` first. No derivative."""
    from jaxlib import lapack  # the kernel's LAPACK pointers are set on its first use

    target = lapack.prepare_lapack_call("syevd_ffi", np.dtype(a.dtype))
    batch, n = a.shape[:-2], a.shape[-1]
    out = (
        jax.ShapeDtypeStruct(a.shape, a.dtype),
        jax.ShapeDtypeStruct((*batch, n), a.dtype),
        jax.ShapeDtypeStruct(batch, jnp.int32),
    )
    call = jax.ffi.ffi_call(target, out, vmap_method="broadcast_all", input_output_aliases={0: 0})
    _, w, info = call(a, mode=np.uint8(ord("N")), uplo=np.uint8(ord(uplo)))
    return jnp.where((info == 0)[..., None], w, jnp.nan)


def _nonzero(v):
    # an exact zero pivot (lambda equal to an eigenvalue of a leading or trailing block) is
    # replaced by a tiny one, as LAPACK's twisted factorisations do: the ratios stay finite
    return jnp.where(v == 0, jnp.sqrt(jnp.finfo(v.dtype).tiny), v)


def first_entries_squared(d, e, lam):
    """z_i[0]^2 of the unit eigenvectors of the tridiagonal T (diagonal d, off-diagonal e) at
    its eigenvalues ``lam``: -1 / gamma'(lambda_i), gamma the backward recurrence's last pivot
    gamma_k = d_k - l - e_k^2 / gamma_(k+1), differentiated alongside. Exact to eps ||T|| /
    gap where e_1 couples to every eigenvector (the module's doc says where not)."""

    # every recurrence of this section is a scan: unrolled over n = 23, the program took
    # 4 x as long to compile (3.5 s against 0.8 s for this module's part) and ran slower
    def step(carry, de):
        pivot, slope = carry
        pivot = _nonzero(pivot)
        ratio = de[1] * de[1] / pivot
        return (de[0] - lam - ratio, -1.0 + ratio * slope / pivot), None

    start = (d[-1] - lam, -jnp.ones_like(lam))
    (_, slope), _ = jax.lax.scan(step, start, (d[:-1], e), reverse=True)
    return -1.0 / slope


def _pivots(s, e, reverse: bool):
    """The pivots of T - lam I's LDL^T (``reverse``: its UDU^T), diagonal s, off-diagonal e."""

    def step(prev, se):
        pivot = _nonzero(se[0] - se[1] ** 2 / prev)
        return pivot, pivot

    first = _nonzero(s[-1] if reverse else s[0])
    _, rest = jax.lax.scan(step, first, (s[:-1] if reverse else s[1:], e), reverse=reverse)
    return jnp.concatenate([rest, first[None]] if reverse else [first[None], rest])


def tridiagonal_null_vector(d, e, lam):
    """Unit vector z with (T - lam I) z ~ 0 for an eigenvalue ``lam`` of the tridiagonal T
    (diagonal d, off-diagonal e): the twisted factorisation at its smallest twist pivot
    (Parlett and Dhillon's choice), then z grown outward from the twist by the two bidiagonal
    factors' ratios."""
    n = d.shape[0]
    s = d - lam
    down, up = _pivots(s, e, False), _pivots(s, e, True)
    twist = jnp.argmin(jnp.abs(down + up - s))
    k = np.arange(n - 1)
    above = jnp.where(k < twist, -e / down[:-1], 1.0)  # z_k = above_k z_(k+1), k < twist
    below = jnp.where(k >= twist, -e / up[1:], 1.0)  # z_(k+1) = below_k z_k, k >= twist
    z = jnp.concatenate([jnp.flip(jnp.cumprod(jnp.flip(above))), jnp.ones(1, d.dtype)])
    z = z * jnp.concatenate([jnp.ones(1, d.dtype), jnp.cumprod(below)])
    return z / jnp.linalg.norm(z)


def apply_reflectors(reduced, taus, z):
    """Q z for Q = H_0 ... H_(n-2), sytrd's lower reflectors stored below the first
    subdiagonal of ``reduced`` (H_i = I - tau_i v v^T, v = (0 .. 0, 1, reduced[i+2:, i]))."""
    n = reduced.shape[0]
    rows, cols = np.arange(n)[:, None], np.arange(n - 1)[None, :]
    v = jnp.where(rows > cols + 1, reduced[:, : n - 1], (rows == cols + 1).astype(z.dtype))

    def step(z, tv):  # a sum, not a dot: its order is fixed whatever the batch
        return z - tv[0] * tv[1] * jnp.sum(tv[1] * z), None

    return jax.lax.scan(step, z, (taus, v.T), reverse=True)[0]


class DofSpectrum(NamedTuple):
    """Every eigenvalue of symmetric A and each unit eigenvector's squared entry at one DOF
    (``row_squared``), with what :func:`dof_spectrum_vector` needs for one eigenvector."""

    eigenvalues: jnp.ndarray
    row_squared: jnp.ndarray
    excess: jnp.ndarray  # sum(row_squared) - 1: ~ n eps where every residue is exact
    reduced: jnp.ndarray
    diagonal: jnp.ndarray
    off: jnp.ndarray
    taus: jnp.ndarray
    perm: np.ndarray


def dof_spectrum(a: jnp.ndarray, dof: int) -> DofSpectrum:
    """A's eigenvalues (ascending) and every unit eigenvector's squared entry at ``dof`` (one
    design; vmap for a batch), without the eigenvectors. No derivative."""
    n = a.shape[-1]
    perm = np.array([dof] + [i for i in range(n) if i != dof])
    reduced, diag, off, taus = jax.lax.linalg.tridiagonal(a[perm][:, perm], lower=True)
    band = np.subtract.outer(np.arange(n), np.arange(n))
    t = jnp.where((band == 0) | (band == 1), reduced, 0.0)  # JAX's lower = LAPACK's upper
    lam = eigenvalues_only(t, "U")
    squares = first_entries_squared(diag, off, lam)
    excess = jnp.sum(squares) - 1.0
    return DofSpectrum(lam, squares, excess, reduced, diag, off, taus, perm)


def dof_spectrum_vector(spec: DofSpectrum, index) -> jnp.ndarray:
    """The unit eigenvector of eigenvalue ``index`` (traced int) of :func:`dof_spectrum`'s A."""
    z = tridiagonal_null_vector(spec.diagonal, spec.off, spec.eigenvalues[index])
    return apply_reflectors(spec.reduced, spec.taus, z)[np.argsort(spec.perm)]
