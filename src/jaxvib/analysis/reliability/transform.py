"""The isoprobabilistic (Nataf / Gaussian-copula) map from standard-normal space to the inputs.

    u ~ N(0, I)  ->  z = L u  ->  x_i = F_i^-1(Phi(z_i))

with L the lower Cholesky factor of the study's Gaussian-copula correlation R (``L = I`` when
``study.correlation`` is None). Because the study *defines* its dependence as a Gaussian copula
with matrix R, this map is exact: no Nataf correction of the correlation is needed (that is
only needed when a correlation of the x themselves is prescribed). The Jacobian is

    dx_i / du_j = phi(z_i) / f_i(x_i) * L_ij,

so grad_u f = J^T grad_x f is exact given the exact grad_x f of the evaluator. The second
derivative of each marginal map, x_i'' = x_i' (-z_i - (d ln f_i / dx) x_i'), with d ln f_i / dx
in closed form for each distribution of :mod:`jaxvib.sampling`, gives the exact Hessian

    H_u f = L^T (D H_x f D + diag(grad_x f * x'')) L,   D = diag(x').

x_i is computed by the input's own ``ppf`` (the same function the sampler uses); the density
f_i by its frozen scipy.stats distribution (``VariedParameter.dist``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special

from jaxvib.study import Study, VariedParameter


@dataclass(frozen=True)
class NatafTransform:
    """u (standard normal, independent) -> inputs x, with its Jacobian."""

    names: tuple[str, ...]
    varied: tuple[VariedParameter, ...]
    chol: np.ndarray | None  # lower Cholesky factor of the copula correlation, or None

    @classmethod
    def from_study(cls, study: Study) -> NatafTransform:
        return cls.from_inputs(study.varied, study.correlation)

    @classmethod
    def from_inputs(
        cls, varied: Sequence[VariedParameter], correlation: np.ndarray | None = None
    ) -> NatafTransform:
        chol = None
        if correlation is not None:
            try:
                chol = np.linalg.cholesky(np.asarray(correlation, dtype=np.float64))
            except np.linalg.LinAlgError:
                raise ValueError("correlation matrix is not positive definite") from None
        return cls(tuple(v.name for v in varied), tuple(varied), chol)

    @property
    def dim(self) -> int:
        return len(self.names)

    def z_of_u(self, u: np.ndarray) -> np.ndarray:
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        return u if self.chol is None else u @ self.chol.T

    def x_of_u(self, u: np.ndarray) -> np.ndarray:
        """(n, d) standard-normal points -> (n, d) input values."""
        z = self.z_of_u(u)
        return self._x_of_z(z)

    def _x_of_z(self, z: np.ndarray) -> np.ndarray:
        cols = []
        for j, vp in enumerate(self.varied):
            # lower tail by ndtr(z), upper tail by the survival function: keeps 1 - Phi exact
            p = special.ndtr(z[:, j])
            x = vp.ppf(np.clip(p, 1e-300, 1.0 - 2**-53))
            up = z[:, j] > 0
            if np.any(up):
                x[up] = vp.dist.isf(special.ndtr(-z[up, j]))
            cols.append(x)
        return np.column_stack(cols)

    def jacobian_diag(self, z: np.ndarray, x: np.ndarray) -> np.ndarray:
        """(n, d) dx_i/dz_i = phi(z_i) / f_i(x_i) (0 where the density is 0 or infinite)."""
        out = np.empty_like(x)
        phi = np.exp(-0.5 * z * z) / np.sqrt(2.0 * np.pi)
        for j, vp in enumerate(self.varied):
            dens = vp.dist.pdf(x[:, j])
            with np.errstate(divide="ignore", invalid="ignore"):
                out[:, j] = np.where(dens > 0, phi[:, j] / dens, 0.0)
        return np.where(np.isfinite(out), out, 0.0)

    def grad_u(self, u: np.ndarray, grad_x: np.ndarray) -> np.ndarray:
        """(n, d) grad_u f from (n, d) grad_x f at the points x(u)."""
        z = self.z_of_u(u)
        x = self._x_of_z(z)
        gz = self.jacobian_diag(z, x) * grad_x
        return gz if self.chol is None else gz @ self.chol

    def hessian_u(self, u: np.ndarray, grad_x: np.ndarray, hess_x: np.ndarray) -> np.ndarray:
        """(d, d) Hessian in u of f at one point u (d,), from grad_x f (d,) and H_x f (d, d)."""
        z = self.z_of_u(u)
        x = self._x_of_z(z)
        d1 = self.jacobian_diag(z, x)[0]
        dlog = np.array([dlogpdf(vp, x[0, j]) for j, vp in enumerate(self.varied)])
        d2 = d1 * (-z[0] - dlog * d1)
        h = d1[:, None] * np.asarray(hess_x) * d1[None, :] + np.diag(np.asarray(grad_x) * d2)
        return h if self.chol is None else self.chol.T @ h @ self.chol

    def u_of_x(self, x: np.ndarray) -> np.ndarray:
        """Inverse map: (n, d) input values -> (n, d) standard-normal points."""
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        z = np.column_stack(
            [
                np.where(
                    x[:, j] > vp.dist.median(),
                    -special.ndtri(vp.dist.sf(x[:, j])),
                    special.ndtri(vp.dist.cdf(x[:, j])),
                )
                for j, vp in enumerate(self.varied)
            ]
        )
        if self.chol is None:
            return z
        return np.linalg.solve(self.chol, z.T).T


def dlogpdf(vp: VariedParameter, x: float) -> float:
    """d ln f / dx of a varied input's density at x (inside its support)."""
    a, kind = vp.args, vp.distribution
    if kind == "uniform":
        return 0.0
    if kind in ("normal", "truncnormal"):
        return -(x - a["mean"]) / a["sd"] ** 2
    if kind == "lognormal":
        return -(1.0 + (np.log(x) - np.log(a["median"])) / a["sigma"] ** 2) / x
    if kind == "triangular":
        return 1.0 / (x - a["low"]) if x < a["mode"] else -1.0 / (a["high"] - x)
    raise ValueError(f"input {vp.name!r}: no density derivative for distribution {kind!r}")
