"""A study's MLRF as a limit state in standard-normal space: the one evaluator every
reliability method of :mod:`jaxvib.analysis.reliability` calls, with the solves counted."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import special

from jaxvib.analysis.reliability.hessian import MlrfHessian
from jaxvib.analysis.reliability.transform import NatafTransform
from jaxvib.estimators.reliability.form import (
    FormResult,
    form_ihlrf,
    importance_sampling,
    inverse_form,
)
from jaxvib.estimators.reliability.regions import values_of
from jaxvib.sampling import unit_samples
from jaxvib.status import usable
from jaxvib.study import Study

if TYPE_CHECKING:
    from jaxvib.evaluate import BatchEvaluator

DIRECTIONS = ("below", "above")
DEFAULT_BATCH = 64  # a small evaluator batch: a FORM step evaluates one point per trial
CLUSTER_NOTE = (
    "the MLRF is a {}-fold repeated frequency at the design point: its Hessian is not defined"
)


class ReliabilityProblem:
    """A study's MLRF as a function of standard-normal u, with the solves counted.

    One compiled :class:`jaxvib.evaluate.BatchEvaluator` (gradients on) serves MC, FORM and IS.
    """

    def __init__(
        self,
        study: Study,
        *,
        batch_size: int = DEFAULT_BATCH,
        evaluator: BatchEvaluator | None = None,
    ):
        if not study.gradients:
            study = study.replace(gradients=True)
        self.study = study
        self.transform = NatafTransform.from_study(study)
        self.names = self.transform.names
        if evaluator is None:
            from jaxvib.evaluate import BatchEvaluator

            evaluator = BatchEvaluator(study, batch_size=batch_size)
        self.evaluator = evaluator
        self.solver_calls = 0
        self._hessian = None

    def mlrf_u(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(MLRF (n,) Hz, grad_u MLRF (n, d), ok (n,)) at standard-normal points u (n, d)."""
        u = np.atleast_2d(np.asarray(u, dtype=np.float64))
        x = self.transform.x_of_u(u)
        out = self.evaluator({n: x[:, j] for j, n in enumerate(self.names)})
        self.solver_calls += len(u)
        mlrf = np.asarray(out["mlrf_hz"], dtype=np.float64)
        grad_x = out.gradient_of(self.names)
        ok = usable(out["status"]) & np.isfinite(mlrf)
        ok &= np.all(np.isfinite(grad_x), axis=1)
        return mlrf, self.transform.grad_u(u, grad_x), ok

    def limit_state(self, threshold: float, direction: str):
        """g(u) = s (MLRF - F): failure (g <= 0) is MLRF <= F for below, >= F for above."""
        s = direction_sign(direction)

        def g(u):
            mlrf, grad, ok = self.mlrf_u(u)
            return s * (mlrf - threshold), s * grad, ok

        return g

    def values(self, threshold: float, direction: str):
        """g(u) -> (n,) for the samplers (NaN where a row is not usable)."""
        return values_of(self.limit_state(threshold, direction))

    def hessian_u(self, u: np.ndarray, direction: str) -> tuple[np.ndarray, np.ndarray, str]:
        """(grad_u g, H_u g, note) of g = s (MLRF - F) at one point u (d,): the mode the rule
        selects there (one evaluator call), its exact Hessian in x
        (:class:`~jaxvib.analysis.reliability.hessian.MlrfHessian`) through the Nataf map.
        ``note`` is a warning where the selected frequency is repeated there (a cluster: the
        branch's Hessian is not defined), else ""."""
        if self._hessian is None:
            self._hessian = MlrfHessian(self.study)
        s = direction_sign(direction)
        u = np.asarray(u, dtype=np.float64)
        x = self.transform.x_of_u(u[None, :])
        out = self.evaluator({n: x[:, j] for j, n in enumerate(self.names)})
        self.solver_calls += 1
        index = int(out["mlrf_mode"][0])
        if index < 0:
            raise ValueError(f"SORM: the design point {x[0]} has no usable MLRF")
        cluster = int(np.asarray(out.get("mlrf_cluster", [1]))[0])
        note = CLUSTER_NOTE.format(cluster) if cluster > 1 else ""
        _, grad_x, hess_x = self._hessian(x[0], index)
        grad_u = self.transform.grad_u(u[None, :], grad_x[None, :])[0]
        return s * grad_u, s * self.transform.hessian_u(u, grad_x, hess_x), note

    def monte_carlo_values(self, n: int, seed: int) -> tuple[np.ndarray, int, int]:
        """(ok MLRF values, n, calls) of n iid points."""
        d = len(self.names)
        before = self.solver_calls
        values = []
        step = max(self.evaluator.batch, 4096)
        for lo in range(0, n, step):
            hi = min(n, lo + step)
            u = special.ndtri(unit_samples("mc", d, seed, lo, hi, n))
            mlrf, _, ok = self.mlrf_u(u)
            values.append(mlrf[ok])
        return np.concatenate(values), n, self.solver_calls - before

    def x_of(self, u: np.ndarray) -> dict[str, float]:
        """The inputs (by name) at one standard-normal point u (d,)."""
        x = self.transform.x_of_u(np.asarray(u, dtype=np.float64)[None, :])[0]
        return dict(zip(self.names, map(float, x), strict=True))

    def form(self, threshold: float, direction: str, **options) -> tuple[FormResult, dict]:
        res = form_ihlrf(self.limit_state(threshold, direction), len(self.names), **options)
        x = self.transform.x_of_u(res.u_star[None, :])[0]
        return res, dict(zip(self.names, map(float, x), strict=True))

    def importance(self, threshold, direction, centre, n, seed, confidence=0.95):
        g = self.limit_state(threshold, direction)
        return importance_sampling(g, centre, n, seed=seed, confidence=confidence)

    def threshold_for(self, p: float, direction: str) -> tuple[float, int]:
        """The threshold at which FORM gives P = p (inverse FORM); (F, solver calls)."""
        s = direction_sign(direction)

        def h(u):
            mlrf, grad, ok = self.mlrf_u(u)
            return s * mlrf, s * grad, ok

        beta = float(-special.ndtri(p))
        _, value, calls = inverse_form(h, len(self.names), beta)
        return s * value, calls


def direction_sign(direction: str) -> float:
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be 'below' or 'above'; got {direction!r}")
    return 1.0 if direction == "below" else -1.0
