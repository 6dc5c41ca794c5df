"""SORM at a FORM design point from the limit state's exact Hessian: the principal curvatures
of the limit-state surface and the probabilities of Breitung (1984) and Tvedt (1984).

At the design point u* (|u*| = beta > 0) with gradient grad g and Hessian H, the surface
g = 0 has the principal curvatures kappa_i, the eigenvalues of Q^T H Q / |grad g| with Q
(d, d - 1) an orthonormal basis of the tangent plane (orthogonal to alpha = -grad g / |grad g|);
kappa > 0 where the surface bends away from the origin (the failure set is smaller than
FORM's half-space). Then

    Breitung:  P = Phi(-beta) prod (1 + beta kappa_i)^(-1/2)
    Tvedt:     P = A1 + A2 + A3, A1 Breitung's,
               A2 = [beta Phi(-beta) - phi(beta)] [prod (1 + beta k)^-1/2
                                                   - prod (1 + (beta + 1) k)^-1/2],
               A3 = (beta + 1) [beta Phi(-beta) - phi(beta)] [prod (1 + beta k)^-1/2
                                                   - Re prod (1 + (beta + i) k)^-1/2].

Both are asymptotic in beta (Breitung's relative error is O(1 / beta)); both need
1 + beta kappa_i > 0 (else the paraboloid's integral diverges: NaN and a warning).
The Hessian comes from the caller: by autodiff for an analytic g (:func:`jax_hessian`), and
for a study from :mod:`jaxvib.analysis.reliability.hessian`. No finite differences.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import special


@dataclass(frozen=True)
class SormResult:
    beta: float
    p_form: float
    p_breitung: float
    p_tvedt: float
    curvatures: np.ndarray  # (d - 1,) principal curvatures, ascending
    u_star: np.ndarray
    solver_calls: int  # the gradient and Hessian evaluations at u*, beyond FORM's
    warnings: tuple[str, ...] = field(default=())

    def to_frame(self):
        import pandas as pd

        return pd.DataFrame(
            [
                {
                    "method": "sorm",
                    "beta": self.beta,
                    "p_form": self.p_form,
                    "p_breitung": self.p_breitung,
                    "p_tvedt": self.p_tvedt,
                    "kappa_min": float(np.min(self.curvatures, initial=np.nan)),
                    "kappa_max": float(np.max(self.curvatures, initial=np.nan)),
                    "solver_calls": self.solver_calls,
                }
            ]
        )


def principal_curvatures(grad: np.ndarray, hessian: np.ndarray) -> np.ndarray:
    """kappa_i (ascending) of the surface g = 0 at a point with gradient ``grad`` (d,) and
    Hessian ``hessian`` (d, d) of g."""
    grad = np.asarray(grad, dtype=np.float64)
    h = np.asarray(hessian, dtype=np.float64)
    norm = float(np.linalg.norm(grad))
    if norm == 0.0:
        raise ValueError("SORM: zero gradient at the design point")
    alpha = -grad / norm
    # the last d - 1 left singular vectors of alpha span its orthogonal complement
    q = np.linalg.svd(alpha[:, None], full_matrices=True)[0][:, 1:]
    b = q.T @ (0.5 * (h + h.T)) @ q / norm
    return np.linalg.eigvalsh(b)


def breitung(beta: float, kappa: np.ndarray) -> float:
    f = 1.0 + beta * np.asarray(kappa)
    if np.any(f <= 0.0):
        return float("nan")
    return float(special.ndtr(-beta) * np.prod(f**-0.5))


def tvedt(beta: float, kappa: np.ndarray) -> float:
    kappa = np.asarray(kappa, dtype=np.float64)
    if np.any(1.0 + beta * kappa <= 0.0):
        return float("nan")
    phi = np.exp(-0.5 * beta * beta) / np.sqrt(2.0 * np.pi)
    big = beta * special.ndtr(-beta) - phi
    p1 = np.prod((1.0 + beta * kappa) ** -0.5)
    p2 = np.prod((1.0 + (beta + 1.0) * kappa) ** -0.5)
    p3 = np.real(np.prod((1.0 + (beta + 1j) * kappa.astype(complex)) ** -0.5))
    a1 = special.ndtr(-beta) * p1
    return float(a1 + big * (p1 - p2) + (beta + 1.0) * big * (p1 - p3))


def sorm(form, grad: np.ndarray, hessian: np.ndarray, *, solver_calls: int = 0) -> SormResult:
    """SORM at a converged FORM result ``form`` (its u*, beta) from grad g and the Hessian of
    g at u*."""
    warnings = []
    beta = float(form.beta)
    kappa = principal_curvatures(grad, hessian)
    if not form.converged:
        warnings.append(f"FORM did not converge ({form.message}): u* is not a design point")
    if beta <= 0.0:
        warnings.append("beta <= 0 (the median point fails): the SORM formulas do not apply")
        pb = pt = float("nan")
    else:
        pb, pt = breitung(beta, kappa), tvedt(beta, kappa)
        if not np.isfinite(pb):
            warnings.append(
                f"1 + beta kappa <= 0 (kappa_min {kappa.min():.3g}, beta {beta:.3g}): the "
                "surface curves round the origin more tightly than the beta sphere"
            )
    return SormResult(
        beta=beta,
        p_form=float(form.p),
        p_breitung=pb,
        p_tvedt=pt,
        curvatures=kappa,
        u_star=np.asarray(form.u_star, dtype=np.float64).copy(),
        solver_calls=int(solver_calls),
        warnings=tuple(warnings),
    )


def series_sorm(results, correlation_tails: np.ndarray) -> float:
    """The union of several design points' SORM sets, to second order: sum of the SORM P_i less
    the pairwise FORM intersections P_ij (``correlation_tails``, (m, m), the multi-start FORM's
    bivariate tails): the curvature corrects each point's own region, the overlaps stay FORM's."""
    p = np.array([r.p_breitung for r in results])
    return float(p.sum() - np.triu(np.asarray(correlation_tails), 1).sum())


def jax_hessian(scalar_g: Callable) -> Callable[[np.ndarray], np.ndarray]:
    """u (d,) -> the exact Hessian (d, d) of a JAX-traceable scalar limit state g(u)."""
    import jax

    hess = jax.jit(jax.hessian(scalar_g))
    return lambda u: np.asarray(hess(np.asarray(u, dtype=np.float64)))
