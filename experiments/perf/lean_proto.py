"""Prototype: the spectrum and one DOF's row of the eigenvectors without forming them."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def eigvals_only(a, uplo="L"):
    """Eigenvalues (ascending) of symmetric (..., n, n) ``a`` by LAPACK syevd, jobz = N."""
    n = a.shape[-1]
    batch = a.shape[:-2]
    out = (
        jax.ShapeDtypeStruct(a.shape, a.dtype),
        jax.ShapeDtypeStruct((*batch, n), a.dtype),
        jax.ShapeDtypeStruct(batch, jnp.int32),
    )
    from jaxlib import lapack

    target = lapack.prepare_lapack_call("syevd_ffi", np.dtype(a.dtype))
    call = jax.ffi.ffi_call(
        target, out, vmap_method="broadcast_all", input_output_aliases={0: 0},
    )
    _, w, info = call(a, mode=np.uint8(ord("N")), uplo=np.uint8(ord(uplo)))
    return jnp.where((info == 0)[..., None], w, jnp.nan)


def dense_tridiagonal(d, e):
    return jnp.diag(d) + jnp.diag(e, 1) + jnp.diag(e, -1)


def first_row_squares(lam, mu):
    """z_i[0]^2 of T's unit eigenvectors from T's eigenvalues lam and its trailing block's mu
    (the eigenvector-eigenvalue identity), paired so each factor is O(1)."""
    n = lam.shape[0]
    idx = np.array([[k if k < i else k + 1 for k in range(n - 1)] for i in range(n)])
    ratio = (lam[:, None] - mu[None, :]) / (lam[:, None] - lam[idx])
    return jnp.prod(ratio, axis=1)


def twisted_vector(d, e, lam):
    """Unit null vector of T - lam I by a twisted factorisation (T: diagonal d, off e)."""
    n = d.shape[0]
    s = d - lam
    tiny = jnp.finfo(d.dtype).tiny ** 0.5
    e2 = e * e

    def guard(v):
        return jnp.where(v == 0, tiny, v)

    plus = [guard(s[0])]
    for i in range(1, n):
        plus.append(guard(s[i] - e2[i - 1] / plus[-1]))
    minus = [guard(s[n - 1])]
    for i in range(n - 2, -1, -1):
        minus.append(guard(s[i] - e2[i] / minus[-1]))
    plus = jnp.stack(plus)
    minus = jnp.stack(minus[::-1])
    gamma = plus + minus - s
    r = jnp.argmin(jnp.abs(gamma))
    rows = jnp.arange(n)
    # ratios z_i / z_{i+1} above r and z_{i} / z_{i-1} below r
    up = -e / plus[:-1]  # z_i = up_i z_{i+1}, i < r
    down = -e / minus[1:]  # z_{i+1} = down_i z_i, i >= r
    z = [None] * n
    zs = jnp.zeros(n)
    # cumulative products from r outward, without dynamic loops: log-free prefix products
    upc = jnp.where(rows[:-1] < r, up, 1.0)
    downc = jnp.where(rows[:-1] >= r, down, 1.0)
    # z_i (i < r) = prod_{j=i}^{r-1} up_j ; z_i (i > r) = prod_{j=r}^{i-1} down_j
    upprod = jnp.flip(jnp.cumprod(jnp.flip(upc)))  # prod_{j>=i} upc_j
    downprod = jnp.cumprod(downc)  # prod_{j<=i} downc_j
    zs = jnp.concatenate([upprod, jnp.ones(1)]) * jnp.concatenate([jnp.ones(1), downprod])
    del z
    return zs / jnp.linalg.norm(zs)


def apply_q(arr, taus, z):
    """Q z for sytrd's lower reflectors (Q = H(0) ... H(n-2))."""
    n = arr.shape[0]
    rows = np.arange(n)[:, None]
    cols = np.arange(n - 1)[None, :]
    v = jnp.where(rows > cols + 1, arr[:, : n - 1], jnp.where(rows == cols + 1, 1.0, 0.0))
    y = z
    for i in range(n - 2, -1, -1):
        y = y - taus[i] * v[:, i] * (v[:, i] @ y)
    return y


def first_row_by_pivots(d, e, lam):
    """z_i[0]^2 = -1 / gamma'(lam_i), gamma(l) the last backward pivot of T - l I."""
    tiny = jnp.finfo(d.dtype).tiny ** 0.5
    n = d.shape[0]
    e2 = e * e
    piv = d[n - 1] - lam
    dpiv = -jnp.ones_like(lam)
    for i in range(n - 2, -1, -1):
        piv = jnp.where(piv == 0, tiny, piv)
        ratio = e2[i] / piv
        dpiv = -1.0 + ratio * dpiv / piv
        piv = d[i] - lam - ratio
    return -1.0 / dpiv


def band(arr):
    n = arr.shape[-1]
    i = np.arange(n)[:, None] - np.arange(n)[None, :]
    return jnp.where((i == 0) | (i == 1), arr, 0.0)


def lean_solve2(a, d):
    n = a.shape[0]
    perm = np.array([d] + [i for i in range(n) if i != d])
    ap = a[perm][:, perm]
    arr, dd, e, taus = jax.lax.linalg.tridiagonal(ap, lower=True)
    lam = eigvals_only(band(arr), "U")
    sq = first_row_by_pivots(dd, e, lam)
    j = jnp.argmax(sq / lam)
    z = twisted_vector(dd, e, lam[j])
    yp = apply_q(arr, taus, z)
    y = jnp.zeros(n).at[perm].set(yp)
    return lam, sq, y


def lean_solve(a, d):
    """(lam, row_sq (y_i[d]^2 for every i), pick-able machinery) of one symmetric ``a``."""
    n = a.shape[0]
    perm = np.array([d] + [i for i in range(n) if i != d])
    ap = a[perm][:, perm]
    arr, dd, e, taus = jax.lax.linalg.tridiagonal(ap, lower=True)
    t = dense_tridiagonal(dd, e)
    lam = eigvals_only(t)
    mu = eigvals_only(t[1:, 1:])
    sq = first_row_squares(lam, mu)
    j = jnp.argmax(sq / lam)
    z = twisted_vector(dd, e, lam[j])
    yp = apply_q(arr, taus, z)
    y = jnp.zeros(n).at[perm].set(yp)
    return lam, sq, y


def apply_q_orgqr(arr, taus, z):
    n = arr.shape[0]
    refl = jnp.zeros_like(arr).at[1:, : n - 1].set(arr[1:, : n - 1])
    q1 = jax.lax.linalg.householder_product(refl[1:, : n - 1], taus)
    return jnp.concatenate([z[:1], q1 @ z[1:]])


def lean_solve3(a, d):
    n = a.shape[0]
    bar = jax.lax.optimization_barrier
    perm = np.array([d] + [i for i in range(n) if i != d])
    ap = a[perm][:, perm]
    arr, dd, e, taus = jax.lax.linalg.tridiagonal(ap, lower=True)
    lam = eigvals_only(band(arr), "U")
    lam = bar(lam)
    sq = bar(first_row_by_pivots(dd, e, lam))
    j = jnp.argmax(sq / lam)
    z = bar(twisted_vector(dd, e, lam[j]))
    yp = bar(apply_q(arr, taus, z))
    y = yp[np.argsort(perm)]
    return lam, sq, y
