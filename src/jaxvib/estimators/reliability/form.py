"""FORM in standard-normal space: the improved HL-RF iteration and importance sampling at a
design point (FORM from several starts: :mod:`.series`).
Pure numpy on a limit-state callable; no study, no JAX.

A limit state is ``g(u) -> (g (n,), grad_u g (n, d), ok (n,) bool)`` on a batch of points
``u`` (n, d); failure is ``g <= 0``; a point with ``ok`` False (a failed solve) has no value.

iHL-RF (Zhang & Der Kiureghian 1995, "Finite element reliability methods for inelastic
structures", UCB/SEMM-97/05; Der Kiureghian, "First- and second-order reliability methods",
2005): the HL-RF direction

    d_k = [(grad g . u_k - g) / |grad g|^2] grad g - u_k

with a step lambda_k = b^j (j = 0, 1, ...) chosen by Armijo's rule on the merit function
m(u) = |u|^2 / 2 + c_k |g(u)|, c_k = gamma max(|u_k|, |u_k + d_k|) / |grad g(u_k)|, gamma = 2.
c_k > |u_k| / |grad g| makes d_k a descent direction of m (Zhang & Der Kiureghian's condition);
the |u_k + d_k| term (the HL-RF point's distance) lets the full step through from u = 0, and
near convergence c_k tends to the smallest exact penalty 2 |u*| / |grad g|, so steps along a
curved surface are not throttled: m(u_k + lambda d_k) <= m(u_k) + a lambda grad m . d_k.
A trial point whose solve fails counts as not acceptable (the step is halved again).
Hand-written because scipy has no HL-RF: scipy.optimize's SLSQP solves the same
min |u| s.t. g = 0 problem, but without the step control that makes FORM robust to strongly
non-linear g, and it does not report the HL-RF convergence criteria engineers check.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import special

from jaxvib.estimators.reliability.results import (
    SINGLE_POINT_WARNING,
    OneDesignPoint,
    interval_columns,
    normal_ci,
    one_row_frame,
)

__all__ = ["SINGLE_POINT_WARNING", "FormResult", "ImportanceSampling", "LimitState",
           "form_ihlrf", "importance_sampling", "inverse_form"]  # fmt: skip

LimitState = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class FormResult(OneDesignPoint):
    """Design point u* (d,), beta = sign(g(0)) |u*|, P = Phi(-beta), alpha = -grad g/|grad g|
    at u*, importance factors alpha^2 (sum 1); ``solver_calls`` designs evaluated."""

    beta: float
    p: float
    u_star: np.ndarray
    alpha: np.ndarray
    importance: np.ndarray
    g_origin: float
    g_star: float
    iterations: int
    solver_calls: int
    converged: bool
    message: str
    history: tuple[tuple[int, float, float, float], ...]  # (iteration, |u|, g, step)

    def to_frame(self):
        return one_row_frame(
            {
                "method": "form",
                "beta": self.beta,
                "p": self.p,
                "solver_calls": self.solver_calls,
                "converged": self.converged,
                "regions_found": 1,
            }
        )


@dataclass(frozen=True)
class ImportanceSampling(OneDesignPoint):
    """IS estimate of P(g <= 0) with a N(u*, I) proposal; CI from the sample variance of the
    weighted indicator (normal approximation, clipped at 0). Centred at one design point it
    samples one failure region: ``regions_found`` is 1 and ``warnings`` says so."""

    p: float
    se: float
    ci: tuple[float, float]
    cov: float  # se / p
    n: int
    n_ok: int
    n_failed: int
    n_hits: int
    solver_calls: int
    confidence: float
    method = "is"

    def to_frame(self):
        return one_row_frame(
            {
                **interval_columns(self),
                "solver_calls": self.solver_calls,
                "n_failed": self.n_failed,
                "regions_found": 1,
            }
        )


def _one(limit_state: LimitState, u: np.ndarray) -> tuple[float, np.ndarray, bool]:
    g, grad, ok = limit_state(u[None, :])
    ok0 = bool(ok[0]) and bool(np.isfinite(g[0])) and bool(np.all(np.isfinite(grad[0])))
    return float(g[0]), np.asarray(grad[0], dtype=np.float64), ok0


def form_ihlrf(
    limit_state: LimitState,
    dim: int,
    *,
    u0: np.ndarray | None = None,
    tol_g: float = 1e-8,
    tol_u: float = 1e-6,
    max_iter: int = 100,
    gamma: float = 2.0,
    armijo_a: float = 0.1,
    armijo_b: float = 0.5,
    max_backtracks: int = 30,
    beta_max: float = 8.5,
) -> FormResult:
    """The design point of ``limit_state`` by iHL-RF, started at the origin (or ``u0``).

    Converged when |g(u)| <= tol_g * |g(0)| (the limit state is reached, relative to its value
    at the median point) and |u - (alpha . u) alpha| <= tol_u max(1, |u|) (u is parallel to
    -grad g: a stationary point of |u| on g = 0). Stops, not converged, when |u| passes
    ``beta_max`` with g still of the sign it has at the origin (no reachable failure set).
    """
    g0, u, g, grad, calls = _start(limit_state, dim, u0)
    scale = abs(g0) if g0 != 0.0 else 1.0
    history = [(0, float(np.linalg.norm(u)), g, 0.0)]
    converged, message = False, f"not converged in {max_iter} iterations"
    it = 0
    for it in range(1, max_iter + 1):
        if float(np.linalg.norm(grad)) == 0.0:
            message = "zero gradient of the limit state: no design point direction"
            break
        accepted, lam, used = _armijo_step(
            limit_state, u, g, grad, gamma=gamma, a=armijo_a, b=armijo_b, tries=max_backtracks
        )
        calls += used
        if accepted is None:
            message = f"line search failed at iteration {it} (no acceptable step)"
            break
        u, g, grad = accepted
        history.append((it, float(np.linalg.norm(u)), g, lam))
        stop = _stop(u, g, grad, g0, it, tol_g=tol_g * scale, tol_u=tol_u, beta_max=beta_max)
        if stop is not None:
            converged, message = stop
            break
    return _form_result(u, g, grad, g0, it, calls, converged, message, history)


def _start(limit_state: LimitState, dim: int, u0):
    """g(0), and the start point (the origin, or ``u0``) with g and grad g there and the
    calls made; a ValueError where either cannot be evaluated."""
    origin = np.zeros(dim)
    g0, grad0, ok0 = _one(limit_state, origin)
    if not ok0:
        raise ValueError("FORM: the model cannot be evaluated at the median point u = 0")
    if u0 is None:
        return g0, origin, g0, grad0, 1
    u = np.asarray(u0, dtype=np.float64)
    g, grad, ok = _one(limit_state, u)
    if not ok:
        raise ValueError("FORM: the model cannot be evaluated at the start point u0")
    return g0, u, g, grad, 2


def _armijo_step(limit_state: LimitState, u, g, grad, *, gamma, a, b, tries):
    """The iHL-RF step from u (see the module doc): the HL-RF direction, the step halved (by
    ``b``) until Armijo's rule holds on the merit function. Returns ((u, g, grad) at the
    accepted point or None, the step length, the calls made)."""
    norm = float(np.linalg.norm(grad))
    d = ((grad @ u - g) / norm**2) * grad - u
    c = gamma * max(float(np.linalg.norm(u)), float(np.linalg.norm(u + d))) / norm
    merit = 0.5 * (u @ u) + c * abs(g)
    slope = (u + c * np.sign(g) * grad) @ d
    lam, calls = 1.0, 0
    for _ in range(tries):
        trial = u + lam * d
        gt, gradt, okt = _one(limit_state, trial)
        calls += 1
        if okt and 0.5 * (trial @ trial) + c * abs(gt) <= merit + a * lam * slope:
            return (trial, gt, gradt), lam, calls
        lam *= b
    return None, lam, calls


def _stop(u, g, grad, g0, it, *, tol_g, tol_u, beta_max) -> tuple[bool, str] | None:
    """(converged, message) where the iteration ends at u: past ``beta_max`` with g of the
    origin's sign, or converged (|g| <= tol_g, u parallel to -grad g); else None."""
    if np.linalg.norm(u) > beta_max and np.sign(g) == np.sign(g0):
        return False, (
            f"the limit state is not reached within |u| <= {beta_max:g}: the failure set "
            f"is empty or has P < Phi(-{beta_max:g}) = {special.ndtr(-beta_max):.1e}"
        )
    norm = float(np.linalg.norm(grad))
    alpha = -grad / norm if norm > 0 else np.zeros(u.size)
    off = u - (alpha @ u) * alpha
    if abs(g) <= tol_g and np.linalg.norm(off) <= tol_u * max(1.0, np.linalg.norm(u)):
        return True, f"converged in {it} iterations"
    return None


def _form_result(u, g, grad, g0, it, calls, converged, message, history) -> FormResult:
    """The design point u with its beta, P, alpha and importance factors."""
    norm = float(np.linalg.norm(grad))
    alpha = -grad / norm if norm > 0 else np.full(u.size, np.nan)
    beta = float(np.copysign(np.linalg.norm(u), g0))
    return FormResult(
        beta=beta,
        p=float(special.ndtr(-beta)),
        u_star=u.copy(),
        alpha=alpha,
        importance=alpha**2,
        g_origin=g0,
        g_star=g,
        iterations=it,
        solver_calls=calls,
        converged=converged,
        message=message,
        history=tuple(history),
    )


def importance_sampling(
    limit_state: LimitState,
    centre: np.ndarray,
    n: int,
    *,
    seed: int,
    confidence: float = 0.95,
    batch: int = 4096,
) -> ImportanceSampling:
    """P(g(U) <= 0), U ~ N(0, I), from n points of N(centre, I): w = phi(u) / phi(u - centre).

    Rows whose solve fails are left out (the estimate is over the ok rows; their number is
    reported). Points come from numpy's PCG64 seeded with ``seed`` (reproducible).
    """
    centre = np.asarray(centre, dtype=np.float64)
    rng = np.random.default_rng(seed)
    vals, n_ok, n_hits = [], 0, 0
    for lo in range(0, n, batch):
        m = min(batch, n - lo)
        u = centre + rng.standard_normal((m, centre.size))
        g, _, ok = limit_state(u)
        ok = ok & np.isfinite(g)
        logw = -u[ok] @ centre + 0.5 * (centre @ centre)
        hit = g[ok] <= 0.0
        vals.append(np.where(hit, np.exp(logw), 0.0))
        n_ok += int(ok.sum())
        n_hits += int(hit.sum())
    v = np.concatenate(vals) if vals else np.empty(0)
    p = float(v.mean()) if v.size else float("nan")
    se = float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else float("nan")
    return ImportanceSampling(
        p=p,
        se=se,
        ci=normal_ci(p, se, confidence),
        cov=se / p if p > 0 else float("nan"),
        n=n,
        n_ok=n_ok,
        n_failed=n - n_ok,
        n_hits=n_hits,
        solver_calls=n,
        confidence=confidence,
    )


def inverse_form(
    limit_state_value: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
    dim: int,
    beta: float,
    *,
    maxiter: int = 60,
) -> tuple[np.ndarray, float, int]:
    """The point on the sphere |u| = beta where the response h(u) is lowest (scipy SLSQP).

    ``limit_state_value`` gives (h, grad_u h, ok) like a limit state. Returns (u, h(u),
    solver calls). FORM at threshold h(u) then gives P = Phi(-beta): this is how thresholds
    for a target probability are chosen where Monte Carlo has too few hits.
    """
    from scipy.optimize import minimize

    calls = [0]
    cache: dict[bytes, tuple[float, np.ndarray]] = {}

    def fun(u):
        key = np.asarray(u, dtype=np.float64).tobytes()
        if key not in cache:
            h, grad, ok = limit_state_value(np.asarray(u, dtype=np.float64)[None, :])
            calls[0] += 1
            good = bool(ok[0]) and np.isfinite(h[0])
            cache[key] = (float(h[0]), grad[0]) if good else (1e300, np.zeros(dim))
        return cache[key]

    h0, g0 = fun(np.zeros(dim))
    if h0 >= 1e300:
        raise ValueError("inverse FORM: the model cannot be evaluated at the median point")
    norm = float(np.linalg.norm(g0))
    start = -beta * g0 / norm if norm > 0 else np.eye(dim)[0] * beta
    res = minimize(
        fun,
        start,
        jac=True,
        method="SLSQP",
        constraints=[{"type": "eq", "fun": lambda u: u @ u - beta**2, "jac": lambda u: 2 * u}],
        options={"maxiter": maxiter, "ftol": 1e-12},
    )
    u = np.asarray(res.x, dtype=np.float64)
    u *= beta / np.linalg.norm(u)
    h, _ = fun(u)
    return u, h, calls[0]
